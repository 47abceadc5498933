#include "topology.hpp"

#include <algorithm>
#include <array>
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <thread>
#include <vector>

#include "parallel.hpp"

namespace odt {

namespace {

// Local face k omits vertex k (topology.TET_FACES; the order of its three
// vertices does not matter here).
constexpr int FACE[4][3] = {{1, 2, 3}, {0, 3, 2}, {0, 1, 3}, {0, 2, 1}};
// The six edges by their local ends.
constexpr int ENDS[6][2] = {{0, 1}, {0, 2}, {0, 3}, {1, 2}, {1, 3}, {2, 3}};

// Runs body(0) .. body(blocks - 1) each on its own thread (the calling one
// takes block 0): for the few heavy, fixed blocks of a counting sort, which
// parallel_for's hand-out of 16-iteration blocks would run on one thread.
template <typename F>
void each_block(index_t blocks, F&& body) {
  std::vector<std::thread> pool;
  for (index_t w = 1; w < blocks; ++w) pool.emplace_back([&body, w] { body(w); });
  if (blocks > 0) body(0);
  for (auto& th : pool) th.join();
}

inline void sort3(index_t& a, index_t& b, index_t& c) {
  if (a > b) std::swap(a, b);
  if (b > c) std::swap(b, c);
  if (a > b) std::swap(a, b);
}

// A counting sort of the items of m tets into n buckets, in parallel over W
// fixed blocks of tets: block w counts its items per bucket, the counts become
// each block's cursors, block w places its items, so every bucket lists them
// in tet order (and a tet's in its own order) for any thread count.
class TetBuckets {
 public:
  // count(w, t, add): add(bucket, k) for tet t's k items in that bucket (w:
  // its block); start (n + 1 entries) gets each bucket's first position.
  template <typename Count>
  TetBuckets(index_t m, index_t n, int threads, index_t* start, Count count)
      : m_(m),
        W_(std::max<index_t>(1, std::min<index_t>(threads, m / 65536))),
        chunk_((m + W_ - 1) / W_),
        cursor_(static_cast<std::size_t>(W_)) {
    const auto un = static_cast<std::size_t>(n);
    each_block(W_, [&](index_t w) {
      auto& c = cursor_[static_cast<std::size_t>(w)];
      c.assign(un, 0);
      auto add = [&c](index_t bucket, index_t k) {
        c[static_cast<std::size_t>(bucket)] += k;
      };
      for (index_t t = w * chunk_; t < std::min(m_, (w + 1) * chunk_); ++t)
        count(w, t, add);
    });
    start[0] = 0;
    for (std::size_t v = 0; v < un; ++v) {
      index_t at = start[v];
      for (auto& c : cursor_) {
        const index_t k = c[v];
        c[v] = at;
        at += k;
      }
      start[v + 1] = at;
    }
  }
  // place(t, next): next(bucket) is the position of tet t's next item there,
  // in the order count added them
  template <typename Place>
  void place(Place place) {
    each_block(W_, [&](index_t w) {
      auto& c = cursor_[static_cast<std::size_t>(w)];
      auto next = [&c](index_t bucket) { return c[static_cast<std::size_t>(bucket)]++; };
      for (index_t t = w * chunk_; t < std::min(m_, (w + 1) * chunk_); ++t)
        place(t, next);
    });
    cursor_.clear();
    cursor_.shrink_to_fit();
  }
  index_t blocks() const { return W_; }

 private:
  index_t m_, W_, chunk_;
  std::vector<std::vector<index_t>> cursor_;
};

}  // namespace

int match_faces(Tets tets, index_t n, Tets neighbors, int threads) {
  const index_t m = tets.n;
  const auto un = static_cast<std::size_t>(n);
  // A counting sort of the 4 m face uses by their smallest vertex, so every
  // bucket lists its faces in increasing face number 4 t + k.  (The face that
  // omits a tet's smallest vertex starts at the second smallest, the others at
  // the smallest.)
  std::vector<index_t> start(un + 1, 0);
  std::vector<int> repeated(static_cast<std::size_t>(std::max(threads, 1)), 0);
  TetBuckets buckets(m, n, threads, start.data(), [&](index_t w, index_t t, auto add) {
    const index_t* q = tets[t];
    int lo = 0;
    for (int k = 1; k < 4; ++k)
      if (q[k] < q[lo]) lo = k;
    index_t second = -1;
    for (int k = 0; k < 4; ++k)
      if (k != lo && (second < 0 || q[k] < second)) second = q[k];
    repeated[static_cast<std::size_t>(w)] |= q[0] == q[1] || q[0] == q[2] ||
                                             q[0] == q[3] || q[1] == q[2] ||
                                             q[1] == q[3] || q[2] == q[3];
    add(q[lo], 3);
    add(second, 1);
  });
  index_t widest = 0;
  for (std::size_t v = 0; v < un; ++v) widest = std::max(widest, start[v + 1] - start[v]);
  // per use: the face's two larger vertices as b n + c, and its number
  // (not value-initialised: every slot is written below)
  const auto uses = static_cast<std::size_t>(4 * m);
  std::unique_ptr<std::uint64_t[]> key(new std::uint64_t[uses]);
  std::unique_ptr<std::uint32_t[]> face(new std::uint32_t[uses]);
  buckets.place([&](index_t t, auto next) {
    const index_t* q = tets[t];
    for (int k = 0; k < 4; ++k) {
      index_t a = q[FACE[k][0]], b = q[FACE[k][1]], c = q[FACE[k][2]];
      sort3(a, b, c);
      const auto at = static_cast<std::size_t>(next(a));
      key[at] = static_cast<std::uint64_t>(b * n + c);
      face[at] = static_cast<std::uint32_t>(4 * t + k);
    }
  });
  // Each bucket's equal faces met through a small open-addressing table, in
  // the bucket's (face) order: no sort, and the same for any thread count.
  // A face's first use is -1 until a second pairs with it; a third or later
  // use pairs with the one before.  Every face is in one bucket, so the
  // writes are disjoint.
  int bits = 4;
  while ((index_t{1} << bits) < 2 * widest) ++bits;
  const index_t V = std::max<index_t>(1, std::min<index_t>(threads, n / 4096));
  const index_t vchunk = (n + V - 1) / V;
  std::atomic<int> shared{0};
  index_t* nb = neighbors.data;
  each_block(V, [&](index_t w) {
    constexpr std::uint64_t empty = ~std::uint64_t{0};
    const std::size_t most = std::size_t{1} << bits;
    std::vector<std::uint64_t> table_key(most);
    std::vector<std::size_t> table_last(most);  // its latest use
    std::vector<std::uint8_t> table_count(most);
    int found = 0;
    for (index_t v = w * vchunk; v < std::min(n, (w + 1) * vchunk); ++v) {
      const auto lo = static_cast<std::size_t>(start[static_cast<std::size_t>(v)]);
      const auto hi = static_cast<std::size_t>(start[static_cast<std::size_t>(v) + 1]);
      int b = 4;
      while ((std::size_t{1} << b) < 2 * (hi - lo)) ++b;
      const std::uint64_t mask = (std::uint64_t{1} << b) - 1;
      std::fill(table_key.begin(), table_key.begin() + (std::size_t{1} << b), empty);
      for (std::size_t i = lo; i < hi; ++i) {
        const std::uint64_t x = key[i];
        const index_t f = face[i];
        std::uint64_t h = (x * 0x9E3779B97F4A7C15ull) >> (64 - b);
        while (table_key[h] != empty && table_key[h] != x) h = (h + 1) & mask;
        if (table_key[h] != x) {
          table_key[h] = x;
          table_last[h] = i;
          table_count[h] = 1;
          nb[f] = -1;
          continue;
        }
        const index_t prev = face[table_last[h]];
        if (table_count[h] == 1) nb[prev] = f / 4;
        nb[f] = prev / 4;
        if (table_count[h] == 2) found = SHARED_FACE;
        table_count[h] = 2;
        table_last[h] = i;
      }
    }
    if (found) shared.fetch_or(found, std::memory_order_relaxed);
  });
  key.reset();
  face.reset();
  // a tet with one neighbour across two faces shares their four vertices with
  // it: the same tet listed twice (or a repeated vertex, flagged above)
  parallel_for(0, m, threads, [&](index_t t) {
    const index_t* u = neighbors[t];
    for (int i = 0; i < 4; ++i)
      for (int j = i + 1; j < 4; ++j)
        if (u[i] >= 0 && u[i] == u[j])
          shared.fetch_or(SHARED_FACE, std::memory_order_relaxed);
  });
  int status = shared.load();
  for (const int rep : repeated)
    if (rep) status |= REPEATED_VERTEX;
  return status;
}

void vertex_stars(Tets tets, index_t n, Vec<index_t> indptr, Vec<index_t> indices,
                  int threads) {
  const index_t m = tets.n;
  // the counting sort of fill_stars: each star lists its tets in increasing
  // order for any thread count
  TetBuckets buckets(m, n, threads, indptr.data, [&](index_t, index_t t, auto add) {
    for (int k = 0; k < 4; ++k) add(tets[t][k], 1);
  });
  buckets.place([&](index_t t, auto next) {
    for (int k = 0; k < 4; ++k) indices[next(tets[t][k])] = t;
  });
}

std::vector<index_t> unique_edges(Tets tets, index_t n, int threads) {
  const index_t m = tets.n;
  const auto un = static_cast<std::size_t>(n);
  // the higher end of the 6 m edge uses, bucketed by the lower by a counting
  // sort (as match_faces)
  std::vector<index_t> start(un + 1, 0);
  TetBuckets buckets(m, n, threads, start.data(), [&](index_t, index_t t, auto add) {
    for (const auto& e : ENDS) add(std::min(tets[t][e[0]], tets[t][e[1]]), 1);
  });
  // 32-bit vertex numbers (n < 2^32): half the memory traffic of the buckets
  const auto ends = static_cast<std::size_t>(6 * m);
  std::unique_ptr<std::uint32_t[]> hi(new std::uint32_t[ends]);
  buckets.place([&](index_t t, auto next) {
    for (const auto& e : ENDS) {
      const index_t a = tets[t][e[0]], b = tets[t][e[1]];
      hi[static_cast<std::size_t>(next(std::min(a, b)))] =
          static_cast<std::uint32_t>(std::max(a, b));
    }
  });
  // each bucket deduplicated (a stamp per vertex, one array per block of
  // buckets) and sorted in place; unique[v] = how many it keeps
  std::vector<index_t> unique(un + 1, 0);
  const index_t V = std::max<index_t>(1, std::min<index_t>(threads, n / 4096));
  const index_t vchunk = (n + V - 1) / V;
  each_block(V, [&](index_t w) {
    std::vector<std::uint32_t> stamp(un, ~std::uint32_t{0});
    for (index_t v = w * vchunk; v < std::min(n, (w + 1) * vchunk); ++v) {
      std::uint32_t* lo = hi.get() + start[static_cast<std::size_t>(v)];
      const auto at = static_cast<std::size_t>(v);
      const index_t len = start[at + 1] - start[at];
      index_t kept = 0;
      for (index_t i = 0; i < len; ++i) {
        std::uint32_t& seen = stamp[lo[i]];
        if (seen == static_cast<std::uint32_t>(v)) continue;
        seen = static_cast<std::uint32_t>(v);
        lo[kept++] = lo[i];
      }
      std::sort(lo, lo + kept);
      unique[static_cast<std::size_t>(v) + 1] = kept;
    }
  });
  for (std::size_t v = 0; v < un; ++v) unique[v + 1] += unique[v];
  std::vector<index_t> out(static_cast<std::size_t>(2 * unique[un]));
  parallel_for(0, n, threads, [&](index_t v) {
    const std::uint32_t* lo = hi.get() + start[static_cast<std::size_t>(v)];
    index_t* dst = out.data() + 2 * unique[static_cast<std::size_t>(v)];
    const auto at = static_cast<std::size_t>(v);
    const index_t kept = unique[at + 1] - unique[at];
    for (index_t i = 0; i < kept; ++i) {
      dst[2 * i] = v;
      dst[2 * i + 1] = lo[i];
    }
  });
  return out;
}

void face_kinds(Tets tets, Tets neighbors, Vec<const index_t> regions,
                Vec<const index_t> sorted_keys, index_t n, std::int8_t* out,
                int threads) {
  const index_t base = std::max<index_t>(n, 1);
  const index_t* keys_lo = sorted_keys.data;
  const index_t* keys_hi = sorted_keys.data + sorted_keys.n;
  // the vertices of the listed faces: a face with one vertex off them is not
  // listed, and most faces need no binary search (a key names its vertices,
  // each below n; a key naming another vertex matches no face)
  std::vector<char> on_listed(static_cast<std::size_t>(n), 0);
  for (index_t i = 0; i < sorted_keys.n; ++i) {
    const index_t key = sorted_keys[i];
    const index_t v[3] = {key / base / base, key / base % base, key % base};
    if (key >= 0 && v[0] < n)
      for (const index_t w : v) on_listed[static_cast<std::size_t>(w)] = 1;
  }
  // one region (most meshes): no interface, and no random reads of regions
  bool one_region = true;
  for (index_t t = 1; t < regions.n; ++t) one_region &= regions[t] == regions[0];
  parallel_for(0, tets.n, threads, [&](index_t t) {
    const index_t* q = tets[t];
    for (int k = 0; k < 4; ++k) {
      const index_t across = neighbors[t][k];
      std::int8_t kind = 0;
      if (across < 0)
        kind = FACE_BOUNDARY;
      else if (!one_region && regions[t] != regions[across])
        kind = FACE_INTERFACE;
      index_t a = q[FACE[k][0]], b = q[FACE[k][1]], c = q[FACE[k][2]];
      const auto listed = [&](index_t x) {
        return on_listed[static_cast<std::size_t>(x)];
      };
      if (listed(a) && listed(b) && listed(c)) {
        sort3(a, b, c);
        if (std::binary_search(keys_lo, keys_hi, (a * base + b) * base + c))
          kind |= FACE_LISTED;
      }
      out[4 * t + k] = kind;
    }
  });
}

void vertex_marks(Tets tets, const bool* face_mask, Vec<std::int8_t> out) {
  std::fill(out.data, out.data + out.n, std::int8_t{0});
  for (index_t t = 0; t < tets.n; ++t) {
    const index_t* q = tets[t];
    for (int k = 0; k < 4; ++k) out[q[k]] |= 1;
    for (int k = 0; k < 4; ++k) {
      if (!face_mask[4 * t + k]) continue;
      for (int j = 0; j < 3; ++j) out[q[FACE[k][j]]] |= 2;
    }
  }
}

std::vector<index_t> masked_faces(Tets tets, const bool* face_mask) {
  std::vector<std::array<index_t, 3>> rows;
  for (index_t t = 0; t < tets.n; ++t) {
    const index_t* q = tets[t];
    for (int k = 0; k < 4; ++k) {
      if (!face_mask[4 * t + k]) continue;
      index_t a = q[FACE[k][0]], b = q[FACE[k][1]], c = q[FACE[k][2]];
      sort3(a, b, c);
      rows.push_back({a, b, c});
    }
  }
  std::sort(rows.begin(), rows.end());
  rows.erase(std::unique(rows.begin(), rows.end()), rows.end());
  std::vector<index_t> out;
  out.reserve(3 * rows.size());
  for (const auto& r : rows) out.insert(out.end(), r.begin(), r.end());
  return out;
}

void stable_order(Vec<const index_t> keys, index_t n, Vec<index_t> out) {
  std::vector<index_t> start(static_cast<std::size_t>(n) + 1, 0);
  for (index_t i = 0; i < keys.n; ++i) ++start[static_cast<std::size_t>(keys[i]) + 1];
  for (index_t v = 0; v < n; ++v) start[v + 1] += start[v];
  for (index_t i = 0; i < keys.n; ++i)
    out[start[static_cast<std::size_t>(keys[i])]++] = i;
}

void renumber_tets(Tets tets, Vec<const index_t> rows, Vec<const index_t> vertex_map,
                   Tets out, int threads) {
  parallel_for(0, rows.n, threads, [&](index_t i) {
    const index_t* q = tets[rows[i]];
    index_t* o = out[i];
    for (int k = 0; k < 4; ++k) o[k] = vertex_map[q[k]];
  });
}

}  // namespace odt

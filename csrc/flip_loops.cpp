#include "flip_loops.hpp"

#include <algorithm>
#include <atomic>
#include <cstdint>
#include <cstring>
#include <limits>
#include <memory>
#include <vector>

#include "flip_predicates.hpp"
#include "parallel.hpp"
#include "removal.hpp"

namespace odt {
namespace flip {

namespace {

constexpr double INF = std::numeric_limits<double>::infinity();

// The six edges (i, j) of a tet by local vertex, and the other two vertices.
constexpr int EDGE_I[6] = {0, 0, 0, 1, 1, 2};
constexpr int EDGE_J[6] = {1, 2, 3, 2, 3, 3};
constexpr int EDGE_X[6] = {2, 1, 1, 0, 0, 0};
constexpr int EDGE_Y[6] = {3, 3, 2, 3, 2, 1};

// Stack of faces (tet, local k).
struct FaceStack {
  std::vector<index_t> items;
  void push(index_t t, index_t k) {
    items.push_back(t);
    items.push_back(k);
  }
  bool empty() const { return items.empty(); }
  std::size_t size() const { return items.size() / 2; }
};

// Apex e of neighbour o if strictly inside the circumsphere of t, else -1.
index_t violating_apex(Points points, const FlipMesh& m, index_t t, int k, index_t o) {
  const index_t e = opposite_apex(m, t, k, o);
  if (e < 0) return -1;
  const slot_t* q = m.tet(t);
  return inside_sphere(points, q[0], q[1], q[2], q[3], e) ? e : -1;
}

// How many tets ahead a whole-mesh scan asks for the neighbours' slots: the
// scans wait on those reads (a neighbour is often hundreds of slots away), and
// a prefetch changes no value.
constexpr index_t SCAN_AHEAD = 16;

// Append to `out`, in order, every i < n with flag[i] (flags 0 or 1): eight
// at a time, as few are set.
void append_flagged(const unsigned char* flag, index_t n, std::vector<index_t>& out) {
  index_t i = 0;
  for (; i + 8 <= n; i += 8) {
    std::uint64_t word;
    std::memcpy(&word, flag + i, 8);
    if (word == 0) continue;
    for (index_t j = i; j < i + 8; ++j) {
      if (flag[j]) out.push_back(j);
    }
  }
  for (; i < n; ++i) {
    if (flag[i]) out.push_back(i);
  }
}

void prefetch_neighbours(const FlipMesh& m, index_t t) {
  for (int k = 0; k < 4; ++k) {
    const index_t o = m.nb(t)[k];
    if (o > t) __builtin_prefetch(m.tet(o));
  }
}

}  // namespace

int allocate(FlipMesh& m, Tets tets, Tets nbr, const bool* locked, index_t n_points,
             index_t cap, int threads) {
  const index_t n = tets.n;
  if (n_points > MAX_SLOTS || n > MAX_SLOTS) return 3;
  cap = std::min(std::max(cap, n), MAX_SLOTS);
  // the input's slots are written below, on all threads; the spare ones, the
  // parents (read only where a flip rewrote the slot) and the free list are
  // written before they are read (see FlipMesh::grow), so their pages stay
  // untouched, and not resident, until a flip takes them
  m.slots.allocate(cap);
  m.lk.allocate(4 * cap);
  m.parent.allocate(cap);
  m.alive.allocate(cap);
  m.kept.allocate(cap);
  m.free.allocate(cap);
  m.cap = cap;
  m.n_used = n;
  m.n_free = 0;
  // the bindings' index checks ride along (a bad neighbour is never followed)
  std::atomic<bool> bad_tet{false}, bad_nbr{false};
  parallel_for(0, n, threads, [&](index_t i) {
    bool tet_ok = true, nbr_ok = true;
    for (int k = 0; k < 4; ++k) {
      const index_t v = tets[i][k];
      tet_ok &= 0 <= v && v < n_points;
      m.tet(i)[k] = static_cast<slot_t>(v);
      const index_t o = nbr[i][k];
      nbr_ok &= -1 <= o && o < n;
      m.nb(i)[k] = static_cast<slot_t>(o);
      bool lock = locked[4 * i + k];
      // the neighbour's rows only where it has a locked face (4 bytes, not 32)
      if (!lock && 0 <= o && o < n) {
        const bool* lo = locked + 4 * o;
        if (lo[0] | lo[1] | lo[2] | lo[3]) {
          for (int j = 0; j < 4; ++j) {
            if (nbr[o][j] == i && lo[j]) lock = true;
          }
        }
      }
      m.lock(i)[k] = lock;
    }
    if (!tet_ok) bad_tet.store(true, std::memory_order_relaxed);
    if (!nbr_ok) bad_nbr.store(true, std::memory_order_relaxed);
    m.alive[i] = true;
    m.kept[i] = true;
  });
  if (bad_tet.load()) return 1;
  return bad_nbr.load() ? 2 : 0;
}

// For a face abc shared by abcd and abce with e strictly inside the
// circumsphere of abcd: a 2-3 flip if de crosses abc; else a 3-2 flip if de
// passes across an edge of abc with a ring of three free tets; else a 4-4 flip
// if d, e and that edge are coplanar and its ring has four; otherwise the face
// waits until a neighbouring flip changes its surroundings.  The outer faces of
// every flip's new tets are pushed.  B. Joe, CAGD 8 (1991) 123-142.
void delaunay_loop(Points points, FlipMesh& m, index_t max_flips, int guard,
                   double guard_floor, const AngleWindow& window, int threads,
                   index_t* counts) {
  for (int s = 0; s < N_KINDS; ++s) counts[s] = 0;
  const index_t m0 = m.n_used;
  // the first stack: every unlocked face (lower-numbered side) that is not
  // locally Delaunay, found on all threads, pushed in tet order
  std::unique_ptr<unsigned char[], BigFree> violating(
      big_alloc<unsigned char>(static_cast<std::size_t>(4 * m0)));
  parallel_for(0, m0, threads, [&](index_t t) {
    if (t + SCAN_AHEAD < m0) prefetch_neighbours(m, t + SCAN_AHEAD);
    for (int k = 0; k < 4; ++k) {
      const index_t o = m.nb(t)[k];
      violating[4 * t + k] =
          o > t && !m.lock(t)[k] && violating_apex(points, m, t, k, o) >= 0;
    }
  });
  FaceStack stack;
  stack.items.reserve(static_cast<std::size_t>(2 * (2 * m0 + 16)));
  {
    std::vector<index_t> faces;  // 4 t + k
    append_flagged(violating.get(), 4 * m0, faces);
    violating.reset();
    for (const index_t f : faces) stack.push(f / 4, f % 4);
  }
  // non-Delaunay faces that admitted no flip; retried after other flips
  FaceStack waiting;
  index_t flips_at_retry = -1;
  FlipScratch w;
  index_t n_flips = 0;
  while (n_flips < max_flips) {
    if (stack.empty()) {
      if (waiting.empty() || n_flips == flips_at_retry) break;
      // something changed since these faces were found stuck: try again
      for (std::size_t s = 0; s < waiting.size(); ++s) {
        stack.push(waiting.items[2 * s], waiting.items[2 * s + 1]);
      }
      waiting.items.clear();
      flips_at_retry = n_flips;
    }
    const int k = static_cast<int>(stack.items.back());
    stack.items.pop_back();
    const index_t t = stack.items.back();
    stack.items.pop_back();
    if (!m.alive[t] || m.lock(t)[k]) continue;
    const index_t o = m.nb(t)[k];
    if (o < 0) continue;
    const index_t d = m.tet(t)[k];
    const index_t e = violating_apex(points, m, t, k, o);
    if (e < 0) continue;
    if (m.n_used + MAX_NEW >= m.cap) m.grow();
    // 2-3: tet t with one face vertex x replaced by e, for each x
    int bad = -1;
    int n_bad = 0;
    double worst = INF;
    for (int s = 0; s < 3; ++s) {
      const int x = (k + 1 + s) % 4;
      for (int r = 0; r < 4; ++r) w.newv[s][r] = m.tet(t)[r];
      w.newv[s][x] = e;
      const double ori = orient_row(points, w.newv[s]);
      if (!(ori > VOLUME_EPS)) {
        ++n_bad;
        bad = x;
        worst = ori;
      }
    }
    int n_old = 0;
    int n_new = 0;
    int kind = -1;
    if (n_bad == 0) {
      w.old[0] = t;
      w.old[1] = o;
      n_old = 2;
      n_new = 3;
      kind = 0;
    } else if (n_bad == 1) {
      // de passes across the edge of abc opposite local vertex `bad`
      int ei = -1, ej = -1;
      for (int s = 0; s < 4; ++s) {
        if (s != k && s != bad) {
          if (ei < 0) {
            ei = s;
          } else {
            ej = s;
          }
        }
      }
      const int n = edge_ring(m, t, ei, ej, w.ring_t, w.ring_p, nullptr, 0);
      const index_t u = m.tet(t)[ei];
      const index_t v = m.tet(t)[ej];
      if (n == 3) {
        w.tris[0][0] = 0;
        w.tris[0][1] = 1;
        w.tris[0][2] = 2;
        n_new = ring_tets(u, v, w.ring_p, w.tris, 1, w.newv);
      } else if (n == 4 && worst > -COPLANAR_EPS) {
        // d is ring_p[0] or ring_p[1]; e must sit opposite to it
        const int pd = w.ring_p[0] == d ? 0 : 1;
        if (w.ring_p[(pd + 2) % 4] == e) {
          for (int s = 0; s < 3; ++s) {
            w.tris[0][s] = (pd + s) % 4;
            w.tris[1][s] = (pd + 2 + s) % 4;
          }
          n_new = ring_tets(u, v, w.ring_p, w.tris, 2, w.newv);
        }
      }
      if (n_new > 0 && all_positive(points, w.newv, n_new)) {
        for (int s = 0; s < n; ++s) w.old[s] = w.ring_t[s];
        n_old = n;
        kind = kind_of_ring(n);
      } else {
        n_new = 0;
      }
    }
    if (n_new > 0 && guard >= 0) {
      // never lower the minimum quality of the replaced tets (below guard_floor)
      double q_old = INF;
      for (int s = 0; s < n_old; ++s) {
        const slot_t* r = m.tet(w.old[s]);
        q_old = std::min(q_old, quality_row(points, guard, r));
      }
      for (int s = 0; s < n_new; ++s) {
        const double q = quality_row(points, guard, w.newv[s]);
        if (q < std::min(q_old, guard_floor)) {
          n_new = 0;
          break;
        }
      }
    }
    if (n_new > 0 && !window_holds(points, m, w.old, n_old, w.newv, n_new, window)) {
      n_new = 0;
    }
    if (n_new > 0 && apply_flip(m, w.old, n_old, w.newv, n_new, w)) {
      counts[kind] += 1;
      n_flips += 1;
      // only the cavity's outer faces: the new inner faces are locally
      // Delaunay, the flip having made the lower hull of the lifted points
      for (int s = 0; s < n_new; ++s) {
        const index_t slot = w.ids[s];
        for (int r = 0; r < 4; ++r) {
          if (w.match[s][r] >= 0 && m.nb(slot)[r] >= 0 && !m.lock(slot)[r]) {
            stack.push(slot, r);
          }
        }
      }
    } else {
      waiting.push(t, k);
    }
  }
}

namespace {

// The quality driver's per-slot state next to the mesh, grown with it.
struct QualityState {
  Store<bool> cand;   // a candidate of this pass
  Store<bool> start;  // visited in this pass
  Store<bool> nxt;    // created by this pass: a candidate of the next
  Store<double> qual;  // NaN: not measured yet (only what a visit reads is)
  // the quality of slot t, measured on first use
  double at(Points points, const FlipMesh& m, int metric, index_t t) const {
    double& q = qual[t];
    if (q != q) q = quality_row(points, metric, m.tet(t));
    return q;
  }
  // like FlipMesh::grow: what lies past n_used is written before it is read
  void grow(index_t n_used, index_t new_cap) {
    cand.grow(n_used, new_cap);
    start.grow(n_used, new_cap);
    nxt.grow(n_used, new_cap);
    qual.grow(n_used, new_cap);
  }
};

// Work arrays of one visit.
struct VisitScratch {
  FlipScratch f;
  RingScratch ring;
  index_t su[MAX_SANDWICH];
  index_t sw[MAX_SANDWICH];
  index_t tri[MAX_SANDWICH][3];
  double q_new[MAX_NEW];
};

// Visit the starting tets of one pass (`starts`, in slot order: those a flip
// rewrites meanwhile are skipped, the slots it makes are not starting tets),
// flipping where the objective gains.
// Each visit tries the tet's 4 faces (2-3 flip), its 6 edges (edge removal)
// and its 4 faces again (multi-face removal), in that order; a move already
// tried from a lower-numbered starting tet is skipped.  total and count (the
// mesh's total quality and tet count, mu = total / count) are kept exact.
void quality_pass(Points points, FlipMesh& m, QualityState& st,
                  const std::vector<index_t>& starts, const QualityOptions& opt,
                  double floor, bool by_sum, double& total, index_t& count,
                  index_t& n_flips, index_t* counts, VisitScratch& w) {
  const int metric = opt.metric;
  const double min_gain = opt.min_gain;
  auto& newv = w.f.newv;
  auto& old = w.f.old;
  for (const index_t t : starts) {
    if (n_flips >= opt.max_flips) break;
    if (!(m.alive[t] && st.start[t])) continue;  // rewritten by a flip since
    if (m.n_used + SLOTS_PER_VISIT >= m.cap) {
      m.grow();
      st.grow(m.n_used, m.cap);
    }
    for (int move = 0; move < 14; ++move) {
      if (!m.alive[t] || n_flips >= opt.max_flips) break;
      int n_old = 0, n_new = 0, kind = -1;
      double s_old = 0.0;
      if (move < 4) {
        const int k = move;
        const index_t o = m.nb(t)[k];
        if (o < 0 || m.lock(t)[k] || (st.start[o] && o < t && m.alive[o])) continue;
        const index_t e = opposite_apex(m, t, k, o);
        if (e < 0) continue;
        const double q_t = st.at(points, m, metric, t);
        const double q_o = st.at(points, m, metric, o);
        s_old = q_t + q_o;
        // "min": every new tet > lim; "sum": every one >= lo and
        // (s_new - 3 mu) - (s_old - 2 mu) > min_gain, i.e. s_new > need
        const double lim = std::min(q_t, q_o) + min_gain;
        const double lo = std::min(std::min(q_t, q_o), floor);
        const double need = s_old + total / static_cast<double>(count) + min_gain;
        for (int s = 0; s < 3; ++s) {
          const int x = (k + 1 + s) % 4;
          for (int r = 0; r < 4; ++r) newv[s][r] = m.tet(t)[r];
          newv[s][x] = e;
        }
        if (!new_tets_pass(points, metric, newv, 3, by_sum, by_sum ? lo : lim, 0.0,
                           need, w.q_new)) {
          continue;
        }
        old[0] = t;
        old[1] = o;
        n_old = 2;
        n_new = 3;
        kind = 0;
      } else if (move >= 10) {
        const int k = move - 10;
        const index_t o = m.nb(t)[k];
        if (o < 0 || m.lock(t)[k] || (st.start[o] && o < t && m.alive[o])) continue;
        const int n = sandwich(m, t, k, w.su, w.sw, w.tri, newv);
        if (n == 0) continue;
        // skip it if a smaller starting tet of the sandwich tried it
        bool tried = false;
        double q_old = INF;
        for (int s = 0; s < n; ++s) {
          const index_t ra = w.su[s];
          const index_t rb = w.sw[s];
          if ((ra < t && st.start[ra]) || (rb < t && st.start[rb])) tried = true;
          const double qa = st.at(points, m, metric, ra);
          const double qb = st.at(points, m, metric, rb);
          q_old = std::min(q_old, std::min(qa, qb));
          s_old += qa + qb;
        }
        if (tried) continue;
        n_new = n + 2;
        double mu, lo, target;
        if (by_sum) {
          mu = total / static_cast<double>(count);
          lo = std::min(q_old, floor);
          target = s_old - static_cast<double>(2 * n) * mu + min_gain;
        } else {
          mu = 0.0;
          lo = q_old + min_gain;
          target = 0.0;
        }
        if (!new_tets_pass(points, metric, newv, n_new, by_sum, lo, mu, target,
                           w.q_new)) {
          continue;
        }
        for (int s = 0; s < n; ++s) {
          old[2 * s] = w.su[s];
          old[2 * s + 1] = w.sw[s];
        }
        n_old = 2 * n;
        kind = n + 4;  // 3 -> "6-5", 4 -> "8-6", 5 -> "10-7"
      } else {
        const int i = EDGE_I[move - 4];
        const int j = EDGE_J[move - 4];
        // skip the edge if a ring tet r < t was a starting point: tried from r
        // earlier in this pass; the two ring tets next to t first
        index_t o = m.nb(t)[EDGE_X[move - 4]];
        if (0 <= o && o < t && st.start[o]) continue;
        o = m.nb(t)[EDGE_Y[move - 4]];
        if (0 <= o && o < t && st.start[o]) continue;
        const int n = edge_ring(m, t, i, j, w.f.ring_t, w.f.ring_p, st.start.data(), t);
        if (n == 0) continue;
        double q_old = st.at(points, m, metric, t);
        s_old = q_old;
        for (int s = 1; s < n; ++s) {
          const index_t r = w.f.ring_t[s];
          const double qr = st.at(points, m, metric, r);
          q_old = std::min(q_old, qr);
          s_old += qr;
        }
        const index_t u = m.tet(t)[i];
        const index_t v = m.tet(t)[j];
        double mu, lo, target;
        if (by_sum) {
          mu = total / static_cast<double>(count);
          lo = std::min(q_old, floor);
          target = s_old - static_cast<double>(n) * mu + min_gain;
        } else {
          mu = 0.0;
          lo = q_old + min_gain;
          target = lo;
        }
        const double got = best_ring(points, metric, u, v, w.f.ring_p, n, by_sum,
                                     lo, mu, target, w.ring, w.f.tris);
        if (!(got > target)) continue;
        n_new = ring_tets(u, v, w.f.ring_p, w.f.tris, n - 2, newv);
        for (int s = 0; s < n_new; ++s) {
          w.q_new[s] = tet_quality_row(points, metric, newv[s]);
        }
        for (int s = 0; s < n; ++s) old[s] = w.f.ring_t[s];
        n_old = n;
        kind = kind_of_ring(n);
      }
      if (opt.guard >= 0 && !guard_holds(points, m, old, n_old, newv, n_new,
                                         opt.guard, opt.guard_floor)) {
        continue;
      }
      if (!window_holds(points, m, old, n_old, newv, n_new, opt.window)) continue;
      if (apply_flip(m, old, n_old, newv, n_new, w.f)) {
        counts[kind] += 1;
        n_flips += 1;
        total -= s_old;
        count += n_new - n_old;
        for (int s = 0; s < n_new; ++s) {
          const index_t slot = w.f.ids[s];
          st.qual[slot] = w.q_new[s];
          total += w.q_new[s];
          st.nxt[slot] = true;
          st.start[slot] = false;
        }
      }
    }
  }
}

}  // namespace

// J. R. Shewchuk, "Two Discrete Optimization Algorithms for the Topological
// Improvement of Tetrahedral Meshes" (2002): passes repeat, with the tets
// created by the previous pass as candidates, until a pass flips nothing.
void quality_loop(Points points, FlipMesh& m, const bool* cand,
                  const QualityOptions& opt, int threads, index_t* counts) {
  for (int s = 0; s < N_KINDS; ++s) counts[s] = 0;
  const index_t m0 = m.n_used;
  QualityState st;
  st.cand.allocate(m.cap);
  st.start.allocate(m.cap);
  st.nxt.allocate(m.cap);
  st.qual.allocate(m.cap);
  // the starting qualities and flags, on all threads: every tet's for the
  // mean ("sum"), else only the candidates' (a visit measures what it reads:
  // on a few hundred candidates that is a few thousand tets, not all)
  const bool by_sum = opt.objective == 1;
  const double unknown = std::numeric_limits<double>::quiet_NaN();
  // (slots from m0 on are written when a flip takes them, before any read)
  parallel_for(0, m0, threads, [&](index_t t) {
    st.cand[t] = cand[t];
    st.start[t] = false;
    st.nxt[t] = false;
    st.qual[t] = by_sum || cand[t] ? quality_row(points, opt.metric, m.tet(t)) : unknown;
  });
  double floor = opt.floor;
  if (floor != floor && by_sum) {  // NaN: the input's minimum (only "sum" uses it)
    floor = m0 > 0 ? INF : 0.0;
    for (index_t t = 0; t < m0; ++t) floor = std::min(floor, st.qual[t]);
  }
  VisitScratch w;
  std::vector<index_t> starts;
  index_t n_flips = 0;
  for (index_t pass = 0; pass < opt.max_passes; ++pass) {
    const index_t flips_before = n_flips;
    // the starting tets, on all threads (st.at writes slot s's quality only)
    parallel_for(0, m.n_used, threads, [&](index_t s) {
      st.start[s] = st.cand[s] && m.alive[s] &&
                    !(st.at(points, m, opt.metric, s) >= opt.skip_above);
    });
    starts.clear();
    static_assert(sizeof(bool) == 1, "flags are read as bytes");
    append_flagged(reinterpret_cast<const unsigned char*>(st.start.data()), m.n_used,
                   starts);
    // the mesh's total quality ("sum": summed in slot order, as always) and tet
    // count, rebuilt every pass (no drift); every dead slot is on the free list
    double total = 0.0;
    const index_t n_used = m.n_used;
    if (by_sum) {
      for (index_t s = 0; s < n_used; ++s) {
        if (m.alive[s]) total += st.qual[s];
      }
    }
    index_t count = m.n_used - m.n_free;
    quality_pass(points, m, st, starts, opt, floor, by_sum, total, count, n_flips,
                 counts, w);
    if (n_flips == flips_before || n_flips >= opt.max_flips) break;
    // next pass: only tets created by this one can offer new flips
    parallel_for(0, m.n_used, threads, [&](index_t s) {
      st.cand[s] = st.nxt[s];
      st.nxt[s] = false;
    });
  }
}

index_t compact_remap(const FlipMesh& m, Store<index_t>& remap, int threads) {
  // every dead slot is on the free list: none, and the slots keep their numbers
  if (m.n_free == 0) return m.n_used;
  const index_t n = m.n_used;
  remap.allocate(n);
  // the live slots of each block counted, the blocks' first ranks summed up
  // in order, then each block ranked from its own (a rank is an integer: the
  // same whatever the thread count)
  constexpr index_t BLOCK = 1 << 12;
  const index_t n_blocks = (n + BLOCK - 1) / BLOCK;
  std::vector<index_t> first(static_cast<std::size_t>(n_blocks) + 1, 0);
  parallel_for(
      0, n_blocks, threads,
      [&](index_t b) {
        index_t c = 0;
        for (index_t i = b * BLOCK; i < std::min(n, (b + 1) * BLOCK); ++i) {
          c += m.alive[i];
        }
        first[b + 1] = c;
      },
      1);
  for (index_t b = 0; b < n_blocks; ++b) first[b + 1] += first[b];
  parallel_for(
      0, n_blocks, threads,
      [&](index_t b) {
        index_t r = first[b];
        for (index_t i = b * BLOCK; i < std::min(n, (b + 1) * BLOCK); ++i) {
          remap[i] = m.alive[i] ? r++ : -1;
        }
      },
      1);
  return first[n_blocks];
}

void compact(const FlipMesh& m, const Store<index_t>& remap, Tets out_tets,
             Tets out_nbr, bool* out_locked, Vec<index_t> out_parent, bool* out_kept,
             Vec<bool> out_survived, int threads) {
  const bool same = remap.data() == nullptr;  // no dead slot: tet i is slot i
  parallel_for(0, m.n_used, threads, [&](index_t i) {
    const index_t r = same ? i : remap[i];
    if (r < 0) return;
    for (int k = 0; k < 4; ++k) {
      out_tets[r][k] = m.tet(i)[k];
      const index_t o = m.nb(i)[k];
      out_nbr[r][k] = o >= 0 && !same ? remap[o] : o;
      out_locked[4 * r + k] = m.lock(i)[k];
    }
    out_parent[r] = m.parent_of(i);
    out_kept[r] = m.kept[i];
  });
  parallel_for(0, out_survived.n, threads,
               [&](index_t i) { out_survived[i] = m.alive[i] && m.kept[i]; });
}

}  // namespace flip
}  // namespace odt

// The flips shared by both drivers: the ring walk around an edge, the tets of a
// re-triangulated ring (3-2, 4-4 and edge removal), and apply_flip, which
// replaces a cavity's tets by new ones and relinks the neighbours.  Every flip
// builds its new tets combinatorially from the old ones, so their boundary
// equals the cavity's (apply_flip checks it); with every new tet safely
// positive they tile the cavity, whatever the round-off of the predicates.
#include "flips.hpp"

#include <algorithm>
#include <stdexcept>
#include <utility>

namespace odt {
namespace flip {

void FlipMesh::grow() {
  if (cap >= MAX_SLOTS) throw std::length_error("flips: more than 2^31 - 1 slots");
  const index_t new_cap = std::min(cap + cap / 2 + 64, MAX_SLOTS);
  slots.grow(n_used, new_cap);
  lk.grow(4 * n_used, 4 * new_cap);
  parent.grow(n_used, new_cap);
  alive.grow(n_used, new_cap);
  kept.grow(n_used, new_cap);
  free.grow(n_free, new_cap);
  cap = new_cap;
}

namespace {

// Whether (i, j, x, y) is an even permutation of (0, 1, 2, 3).
bool is_even(int i, int j, int x, int y) {
  const int p[4] = {i, j, x, y};
  int inv = 0;
  for (int s = 0; s < 4; ++s) {
    for (int r = s + 1; r < 4; ++r) {
      if (p[s] > p[r]) ++inv;
    }
  }
  return inv % 2 == 0;
}

// Whether the face of `row` omitting local `skip` is {f0, f1, f2}.
template <typename I>
bool face_has(index_t f0, index_t f1, index_t f2, const I* row, int skip) {
  int hits = 0;
  for (int s = 0; s < 4; ++s) {
    if (s != skip) {
      const index_t q = row[s];
      if (q == f0 || q == f1 || q == f2) ++hits;
    }
  }
  return hits == 3;
}

}  // namespace

// On success ring_t[:n] are the tets around the edge (u, v) and ring_p[:n + 1]
// the ring vertices, (u, v, ring_p[s], ring_p[s + 1]) being tet ring_t[s],
// positive.  Returns n, or 0 when the edge cannot be removed: it reaches the
// boundary, a face around it is locked, the ring exceeds MAX_RING tets, or the
// links are inconsistent.  Also 0 as soon as another ring tet r < limit has
// seen[r] (the quality driver: tried from r already); limit <= 0 never reads it.
int edge_ring(const FlipMesh& m, index_t t, int i, int j, index_t* ring_t,
              index_t* ring_p, const bool* seen, index_t limit) {
  const slot_t* q0 = m.tet(t);
  const index_t u = q0[i];
  const index_t v = q0[j];
  int x = -1, y = -1;
  for (int s = 0; s < 4; ++s) {
    if (s != i && s != j) {
      if (x < 0) {
        x = s;
      } else {
        y = s;
      }
    }
  }
  if (!is_even(i, j, x, y)) std::swap(x, y);
  // the ring closes through the face of t omitting y: check that tet first
  const index_t back = m.nb(t)[y];
  if (0 <= back && back < limit && seen[back]) return 0;
  ring_t[0] = t;
  ring_p[0] = q0[x];
  ring_p[1] = q0[y];
  index_t cur = t;
  int ix = x;  // local index in `cur` of the vertex whose opposite face leads on
  int n = 1;
  while (true) {
    if (m.lock(cur)[ix]) return 0;
    const index_t nxt = m.nb(cur)[ix];
    if (nxt < 0) return 0;
    if (nxt == t) break;
    if (n >= MAX_RING || (nxt < limit && seen[nxt])) return 0;
    const index_t pn = ring_p[n];
    const slot_t* q = m.tet(nxt);
    ix = -1;
    index_t w = -1;
    int hits = 0;
    for (int s = 0; s < 4; ++s) {
      if (q[s] == pn) {
        ix = s;
      } else if (q[s] == u || q[s] == v) {
        ++hits;
      } else {
        w = q[s];
      }
    }
    if (ix < 0 || hits != 2 || w < 0) return 0;
    ring_t[n] = nxt;
    ring_p[n + 1] = w;
    cur = nxt;
    ++n;
  }
  if (ring_p[n] != ring_p[0] || n < 3) return 0;
  return n;
}

// With (u, v, p_i, p_i+1) positive, triangle (p_i, p_j, p_k) in ring order gives
// the positive tets (p_i, p_j, p_k, v) and (p_j, p_i, p_k, u).
int ring_tets(index_t u, index_t v, const index_t* ring_p, const index_t (*tris)[3],
              int n_tris, index_t (*newv)[4]) {
  for (int s = 0; s < n_tris; ++s) {
    const index_t pi = ring_p[tris[s][0]];
    const index_t pj = ring_p[tris[s][1]];
    const index_t pk = ring_p[tris[s][2]];
    newv[2 * s][0] = pi;
    newv[2 * s][1] = pj;
    newv[2 * s][2] = pk;
    newv[2 * s][3] = v;
    newv[2 * s + 1][0] = pj;
    newv[2 * s + 1][1] = pi;
    newv[2 * s + 1][2] = pk;
    newv[2 * s + 1][3] = u;
  }
  return 2 * n_tris;
}

bool all_positive(Points points, const index_t (*newv)[4], int n_new) {
  for (int s = 0; s < n_new; ++s) {
    if (!(orient_row(points, newv[s]) > VOLUME_EPS)) return false;
  }
  return true;
}

// The new tets' slots go to w.ids: the old slots first, then the free list,
// then fresh slots.  Every face of every new tet is matched first (w.match:
// >= 0 an outer face of the cavity, -2 - r shared with new tet r) and nothing
// changes unless each outer face is matched exactly once.  New tets inherit the
// parent of old[0]; faces created by the flip are unlocked, outer faces keep
// their lock.  Every slot written loses its `kept` flag.
bool apply_flip(FlipMesh& m, const index_t* old, int n_old, const index_t (*newv)[4],
                int n_new, FlipScratch& w) {
  // outer faces of the cavity: (old tet, local face) whose neighbour is outside
  int n_out = 0;
  for (int s = 0; s < n_old; ++s) {
    const index_t t = old[s];
    for (int k = 0; k < 4; ++k) {
      const index_t o = m.nb(t)[k];
      bool inner = false;
      for (int r = 0; r < n_old; ++r) {
        if (old[r] == o) inner = true;
      }
      if (!inner) {
        w.outer[n_out][0] = t;
        w.outer[n_out][1] = k;
        w.outer[n_out][2] = o;
        w.outer[n_out][3] = m.lock(t)[k] ? 1 : 0;
        w.outer[n_out][4] = 0;  // times matched below
        ++n_out;
      }
    }
  }
  for (int s = 0; s < n_new; ++s) {
    for (int k = 0; k < 4; ++k) {
      const index_t f0 = newv[s][(k + 1) % 4];
      const index_t f1 = newv[s][(k + 2) % 4];
      const index_t f2 = newv[s][(k + 3) % 4];
      index_t found = -1;
      for (int r = 0; r < n_new; ++r) {
        if (r != s) {
          for (int kk = 0; kk < 4; ++kk) {
            const index_t q = newv[r][kk];
            if (q != f0 && q != f1 && q != f2) {
              if (face_has(f0, f1, f2, newv[r], kk)) found = -2 - r;
              break;
            }
          }
          if (found != -1) break;
        }
      }
      if (found == -1) {
        for (int q = 0; q < n_out; ++q) {
          const int skip = static_cast<int>(w.outer[q][1]);
          if (face_has(f0, f1, f2, m.tet(w.outer[q][0]), skip)) {
            found = q;
            break;
          }
        }
      }
      if (found == -1) return false;
      if (found >= 0) w.outer[found][4] += 1;
      w.match[s][k] = found;
    }
  }
  for (int q = 0; q < n_out; ++q) {
    if (w.outer[q][4] != 1) return false;  // not the cavity's boundary
  }
  const index_t par = m.parent_of(old[0]);
  for (int s = 0; s < n_new; ++s) {
    index_t slot;
    if (s < n_old) {
      slot = old[s];
    } else if (m.n_free > 0) {
      m.n_free -= 1;
      slot = m.free[m.n_free];
    } else {
      slot = m.n_used;
      m.n_used += 1;
    }
    w.ids[s] = slot;
    for (int k = 0; k < 4; ++k) m.tet(slot)[k] = static_cast<slot_t>(newv[s][k]);
    m.alive[slot] = true;
    m.kept[slot] = false;
    m.parent[slot] = par;
  }
  for (int s = n_new; s < n_old; ++s) {
    m.alive[old[s]] = false;
    m.free[m.n_free] = old[s];
    m.n_free += 1;
  }
  for (int s = 0; s < n_new; ++s) {
    const index_t slot = w.ids[s];
    for (int k = 0; k < 4; ++k) {
      const index_t f = w.match[s][k];
      if (f <= -2) {
        m.nb(slot)[k] = static_cast<slot_t>(w.ids[-2 - f]);
        m.lock(slot)[k] = false;
      } else {
        const index_t o = w.outer[f][2];
        m.nb(slot)[k] = static_cast<slot_t>(o);
        m.lock(slot)[k] = w.outer[f][3] != 0;
        if (o >= 0) {
          // the face of o pointing back omits o's vertex not on the face
          for (int j = 0; j < 4; ++j) {
            const index_t q = m.tet(o)[j];
            if (q != newv[s][(k + 1) % 4] && q != newv[s][(k + 2) % 4] &&
                q != newv[s][(k + 3) % 4]) {
              m.nb(o)[j] = static_cast<slot_t>(slot);
              break;
            }
          }
        }
      }
    }
  }
  return true;
}

}  // namespace flip
}  // namespace odt

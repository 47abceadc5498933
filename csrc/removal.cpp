#include "removal.hpp"

#include <algorithm>
#include <limits>

#include "tet.hpp"

namespace odt {
namespace flip {

namespace {

// Read the n - 2 triangles of a ring triangulation out of arg.
void read_triangles(const RingScratch& w, int n, index_t (*tris)[3]) {
  index_t todo[MAX_RING][2];
  todo[0][0] = 0;
  todo[0][1] = n - 1;
  int n_todo = 1;
  int n_tris = 0;
  while (n_todo > 0) {
    n_todo -= 1;
    const index_t i = todo[n_todo][0];
    const index_t j = todo[n_todo][1];
    if (j - i < 2) continue;
    const index_t k = w.arg[i][j];
    tris[n_tris][0] = i;
    tris[n_tris][1] = k;
    tris[n_tris][2] = j;
    ++n_tris;
    todo[n_todo][0] = i;
    todo[n_todo][1] = k;
    todo[n_todo + 1][0] = k;
    todo[n_todo + 1][1] = j;
    n_todo += 2;
  }
}

}  // namespace

// Klincsek's programme over the sub-polygons p_i .. p_j: each triangle
// (i, k, j) is coned to v and u, giving two tets, and best[i][j] is the best
// value of the sub-polygon.  Only safely positive tets count (tet_quality).
// "min" prunes every triangle that cannot beat what is known; "sum" drops a
// sub-polygon's candidate when even with every other tet perfect (q = QMAX) it
// could not reach `target`: that bound prunes most quality evaluations and
// never changes the answer.
double best_ring(Points points, int metric, index_t u, index_t v,
                 const index_t* ring_p, int n, bool by_sum, double lo, double mu,
                 double target, RingScratch& w, index_t (*tris)[3]) {
  const double room = 2.0 * (QMAX - mu);  // the most one triangle adds to a sum
  const double edge = by_sum ? 0.0 : std::numeric_limits<double>::infinity();
  for (int i = 0; i < n - 1; ++i) w.best[i][i + 1] = edge;
  for (int span = 2; span < n; ++span) {
    // p_i .. p_j holds span - 1 triangles, the rest of the ring n - 1 - span
    const double need = target - static_cast<double>(n - 1 - span) * room;
    for (int i = 0; i < n - span; ++i) {
      const int j = i + span;
      double b = NO_QUALITY;
      index_t bk = -1;
      const index_t pi = ring_p[i];
      const index_t pj = ring_p[j];
      for (int k = i + 1; k < j; ++k) {
        double val;
        if (by_sum) {
          val = w.best[i][k] + w.best[k][j];
          if (!(val + room > std::max(b, need))) continue;  // -inf, or no matter
        } else {
          val = std::min(w.best[i][k], w.best[k][j]);
          if (!(val > std::max(b, lo))) continue;  // cannot beat what we have
        }
        const index_t pk = ring_p[k];
        double q = tet_quality(points, metric, pi, pk, pj, v);
        if (by_sum) {
          if (!(q >= lo)) continue;
          val += q - mu;
          if (!(val + 0.5 * room > std::max(b, need))) continue;
        } else {
          val = std::min(val, q > lo ? q : NO_QUALITY);
          if (!(val > b)) continue;
        }
        q = tet_quality(points, metric, pk, pi, pj, u);
        if (by_sum) {
          if (!(q >= lo)) continue;
          val += q - mu;
        } else {
          val = std::min(val, q > lo ? q : NO_QUALITY);
        }
        if (val > b) {
          b = val;
          bk = k;
        }
      }
      if (by_sum && !(b > need)) {
        b = NO_QUALITY;
        bk = -1;
      }
      w.best[i][j] = b;
      w.arg[i][j] = bk;
    }
  }
  if (w.arg[0][n - 1] < 0) return NO_QUALITY;
  read_triangles(w, n, tris);
  return w.best[0][n - 1];
}

// With u = tets[t][k] and w the apex across that face, collect every triangle
// sandwiched between them (both (u, tri) and (w, tri) are tets), growing
// across the triangles' edges where the two faces at the edge and the next
// triangle are unlocked.  If they form a polygon of n + 2 vertices without an
// inner vertex, the 2 n tets can be replaced by the n + 2 tets around the new
// edge uw (the inverse of edge removal; Shewchuk's multi-face removal with all
// the faces).  1 would be a 2-3 flip and 2 a 4-4 flip, found elsewhere.
int sandwich(const FlipMesh& m, index_t t, int k, index_t* su, index_t* sw,
             index_t (*tri)[3], index_t (*newv)[4]) {
  const index_t o = m.nb(t)[k];
  if (o < 0 || m.lock(t)[k]) return 0;
  const index_t u = m.tet(t)[k];
  const index_t w = opposite_apex(m, t, k, o);
  if (w < 0) return 0;
  index_t a, b, c;  // (u, a, b, c) positive, so (a, c, b, u) is
  index_t row[4];
  for (int s = 0; s < 4; ++s) row[s] = m.tet(t)[s];
  others_of(Tets{row, 1}, 0, k, a, b, c);  // the row of t alone
  su[0] = t;
  sw[0] = o;
  tri[0][0] = a;
  tri[0][1] = c;
  tri[0][2] = b;
  int n = 1;
  int head = 0;
  while (head < n) {
    const index_t tu = su[head];
    const index_t tw = sw[head];
    for (int e = 0; e < 3; ++e) {
      const index_t p = tri[head][e];
      const index_t q = tri[head][(e + 1) % 3];
      const index_t r = tri[head][(e + 2) % 3];
      const int ku = local_index(m, tu, r);
      const int kw = local_index(m, tw, r);
      if (ku < 0 || kw < 0 || m.lock(tu)[ku] || m.lock(tw)[kw]) continue;
      const index_t un = m.nb(tu)[ku];  // across (u, p, q)
      const index_t wn = m.nb(tw)[kw];  // across (w, p, q)
      if (un < 0 || wn < 0) continue;
      const index_t x = opposite_apex(m, tu, ku, un);
      if (x < 0 || x == w || x != opposite_apex(m, tw, kw, wn)) continue;
      const int ku2 = local_index(m, un, u);
      if (ku2 < 0 || m.nb(un)[ku2] != wn || m.lock(un)[ku2]) continue;
      bool dup = false;
      for (int s = 0; s < n; ++s) {
        if (su[s] == un) dup = true;
      }
      if (dup) continue;
      if (n >= MAX_SANDWICH) return 0;
      su[n] = un;
      sw[n] = wn;
      // the triangle across edge (p, q), oriented like its neighbour
      tri[n][0] = q;
      tri[n][1] = p;
      tri[n][2] = x;
      ++n;
    }
    ++head;
  }
  if (n < 3) return 0;
  // a disk without an inner vertex has n + 2 boundary edges; each gives the new
  // tet (p, q, w, u), positive when uw crosses the polygon
  int n_new = 0;
  for (int s = 0; s < n; ++s) {
    for (int e = 0; e < 3; ++e) {
      const index_t p = tri[s][e];
      const index_t q = tri[s][(e + 1) % 3];
      bool inner = false;
      for (int r = 0; r < n; ++r) {
        for (int f = 0; f < 3; ++f) {
          if (tri[r][f] == q && tri[r][(f + 1) % 3] == p) inner = true;
        }
      }
      if (!inner) {
        if (n_new >= n + 2) return 0;
        newv[n_new][0] = p;
        newv[n_new][1] = q;
        newv[n_new][2] = w;
        newv[n_new][3] = u;
        ++n_new;
      }
    }
  }
  if (n_new != n + 2) return 0;
  // the boundary visits each of its vertices once (no pinched polygon), so
  // every new face (p, w, u) lies on exactly two new tets
  for (int s = 0; s < n_new; ++s) {
    for (int r = s + 1; r < n_new; ++r) {
      if (newv[s][0] == newv[r][0]) return 0;
    }
  }
  return n;
}

bool new_tets_pass(Points points, int metric, const index_t (*newv)[4], int n_new,
                   bool by_sum, double lo, double shift, double target,
                   double* q_new) {
  double acc = 0.0;
  for (int s = 0; s < n_new; ++s) {
    const double q = tet_quality_row(points, metric, newv[s]);
    q_new[s] = q;
    acc += q - shift;
    bool ok;
    if (by_sum) {
      // every tet not scored yet counted at its best, QMAX
      const double rest = static_cast<double>(n_new - 1 - s) * (QMAX - shift);
      ok = q >= lo && acc + rest > target;
    } else {
      ok = q > lo;
    }
    if (!ok) return false;
  }
  return true;
}

bool guard_holds(Points points, const FlipMesh& m, const index_t* old, int n_old,
                 const index_t (*newv)[4], int n_new, int guard, double guard_floor) {
  double lo = guard_floor;
  for (int s = 0; s < n_old; ++s) {
    lo = std::min(lo, quality_row(points, guard, m.tet(old[s])));
  }
  for (int s = 0; s < n_new; ++s) {
    if (quality_row(points, guard, newv[s]) < lo) return false;
  }
  return true;
}

bool window_holds(Points points, const FlipMesh& m, const index_t* old, int n_old,
                  const index_t (*newv)[4], int n_new, const AngleWindow& window) {
  if (!window.on) return true;
  double old_excess = -WINDOW_FLAT;
  for (int s = 0; s < n_old; ++s) {
    const slot_t* q = m.tet(old[s]);
    const index_t row[4] = {q[0], q[1], q[2], q[3]};
    old_excess = std::max(old_excess, window_excess_row(points, window, row));
  }
  const double limit = window_limit(old_excess);
  for (int s = 0; s < n_new; ++s) {
    if (window_excess_row(points, window, newv[s]) > limit) return false;
  }
  return true;
}

}  // namespace flip
}  // namespace odt

// Optimisation-based smoothing of the vertices of the worst tets.
//
// ODT smoothing raises the mean quality but ignores the worst element, so each
// vertex of the worst tets moves to maximise the minimum quality of its star, a
// non-smooth problem.  Each step takes the tets of the star within active_gap of
// the worst (the active set), finds the steepest ascent direction of their
// minimum (the min-norm point of the convex hull of their gradients, Gilbert's
// algorithm; Freitag & Ollivier-Gooch 1997, IJNME 40, 3979-4002) and
// line-searches along it, accepting only a strict gain of the star's minimum.
// Qualities are signed (negative when inverted), so every accepted move keeps
// the star valid.  Gradients: the analytic one for the radius ratio, central
// differences of one tet's quality otherwise.  Same operations in the same order
// as the numba kernel (optimize._optimize_vertex), bit for bit.
#include "optimize.hpp"

#include <algorithm>
#include <cmath>
#include <vector>

#include "lanes.hpp"
#include "parallel.hpp"
#include "tet.hpp"

namespace odt {

namespace {

// A star's tets by component, corners in each tet's own order (the metrics'
// bits depend on it), with the moving vertex's place: c[3 i + k][j] is
// coordinate k of corner i of star tet j, at[j] (0.0 to 3.0) where v is.
struct StarCorners {
  static constexpr int kArrays = 13;  // doubles per star tet
  double* c[12];
  double* at;
  index_t n;
  void gather(Points points, Tets tets, Vec<const index_t> indices, index_t start,
              index_t stop, index_t v, double* buf) {
    n = stop - start;
    for (int r = 0; r < 12; ++r) c[r] = buf + r * n;
    at = buf + 12 * n;
    for (index_t j = 0; j < n; ++j) {
      const index_t* q = tets[indices[start + j]];
      for (int i = 0; i < 4; ++i) {
        const double* p = points[q[i]];
        c[3 * i][j] = p[0];
        c[3 * i + 1][j] = p[1];
        c[3 * i + 2][j] = p[2];
        if (q[i] == v) at[j] = static_cast<double>(i);
      }
    }
  }
};

// qual[j] = tet_quality_at(star tet j, v at x) for the radius ratio, the min
// sine and their minimum (lanes.hpp; the mean ratio's cbrt stays scalar).
template <int Metric>
__attribute__((always_inline)) inline void star_loop(const double* x, index_t n, const double* const* c,
                      const double* __restrict at, double* __restrict qual) {
  const double* __restrict c0 = c[0];
  const double* __restrict c1 = c[1];
  const double* __restrict c2 = c[2];
  const double* __restrict c3 = c[3];
  const double* __restrict c4 = c[4];
  const double* __restrict c5 = c[5];
  const double* __restrict c6 = c[6];
  const double* __restrict c7 = c[7];
  const double* __restrict c8 = c[8];
  const double* __restrict c9 = c[9];
  const double* __restrict c10 = c[10];
  const double* __restrict c11 = c[11];
  const double x0 = x[0], x1 = x[1], x2 = x[2];
  for (index_t j = 0; j < n; ++j) {
    // every load first, then selects (a load under a condition is a branch)
    const double w = at[j];
    const double q[12] = {c0[j], c1[j], c2[j], c3[j], c4[j],  c5[j],
                          c6[j], c7[j], c8[j], c9[j], c10[j], c11[j]};
    const double p0[3] = {w == 0.0 ? x0 : q[0], w == 0.0 ? x1 : q[1],
                          w == 0.0 ? x2 : q[2]};
    const double p1[3] = {w == 1.0 ? x0 : q[3], w == 1.0 ? x1 : q[4],
                          w == 1.0 ? x2 : q[5]};
    const double p2[3] = {w == 2.0 ? x0 : q[6], w == 2.0 ? x1 : q[7],
                          w == 2.0 ? x2 : q[8]};
    const double p3[3] = {w == 3.0 ? x0 : q[9], w == 3.0 ? x1 : q[10],
                          w == 3.0 ? x2 : q[11]};
    qual[j] = lane_quality<Metric>(p0, p1, p2, p3);
  }
}

ODT_LANES
void star_lanes(const double* x, index_t n, const double* const* c,
                const double* __restrict at, int metric, double* __restrict qual) {
  if (metric == RADIUS_RATIO) {
    star_loop<RADIUS_RATIO>(x, n, c, at, qual);
  } else if (metric == DIHEDRAL) {
    star_loop<DIHEDRAL>(x, n, c, at, qual);
  } else {
    star_loop<COMBINED>(x, n, c, at, qual);
  }
}

// star_min over the gathered star: each tet's value into qual, the minimum in
// star order.
double gathered_min(Points points, Tets tets, Vec<const index_t> indices,
                    index_t start, index_t stop, index_t v, const double* x,
                    int metric, const StarCorners& star, double* qual) {
  if (metric == MEAN_RATIO) {
    return star_min(points, tets, indices, start, stop, v, x, metric, qual);
  }
  star_lanes(x, star.n, star.c, star.at, metric, qual);
  double worst = kInf;
  for (index_t j = 0; j < star.n; ++j) {
    if (qual[j] < worst) worst = qual[j];
  }
  return worst;
}

// Raise the minimum quality of v's star.  qual, grads (3 per tet), guard_q and
// corners (StarCorners::kArrays per tet) are scratch of at least the star's
// size.  With guard >= 0 a step is taken
// only if the star's minimum of that metric stays at least min(its old value,
// guard_floor).  Returns whether v moved.
bool optimize_vertex(Points points, Tets tets, Stars stars, index_t v,
                     const OptimizeParams& p, const Slide& slide, double* qual,
                     double* grads, double* guard_q, double* corners) {
  const Vec<const index_t> indices = stars.indices;
  const index_t start = stars.indptr[v], stop = stars.indptr[v + 1];
  if (stop == start) return false;
  double x[3] = {points[v][0], points[v][1], points[v][2]};
  double xt[3], g[3];
  const double scale = star_scale(points, tets, indices, start, stop, v);
  const double fd = 1e-6 * scale;
  double step = 0.05 * scale;
  StarCorners star;
  star.gather(points, tets, indices, start, stop, v, corners);
  double q0 = gathered_min(points, tets, indices, start, stop, v, x, p.metric, star, qual);
  if (q0 <= 0.0) return false;  // an inverted or flat star is not ours to repair
  double guard_limit = -kInf;
  if (p.guard >= 0) {
    guard_limit = std::min(
        gathered_min(points, tets, indices, start, stop, v, x, p.guard, star, guard_q),
        p.guard_floor);
  }
  const double window_max =
      p.window.on
          ? window_limit(star_window(points, tets, indices, start, stop, v, x, p.window))
          : 0.0;
  const int mode = slide.mode[v];
  const double* dir = slide.direction[v];
  bool improved_any = false;
  for (int s = 0; s < p.max_steps; ++s) {
    // gradients of the active tets (within active_gap of the worst)
    index_t n_act = 0;
    for (index_t j = start; j < stop; ++j) {
      if (!(qual[j - start] <= q0 + p.active_gap)) continue;
      const index_t t = indices[j];
      double* gj = grads + 3 * n_act;
      if (p.metric == RADIUS_RATIO) {
        // the radius ratio's analytic gradient (one pass, not six)
        int k = 0;
        while (tets[t][k] != v) ++k;
        index_t a, b, c;
        others_of(tets, t, k, a, b, c);
        rho_and_gradient(x, points[a], points[b], points[c], g);
        gj[0] = g[0];
        gj[1] = g[1];
        gj[2] = g[2];
      } else {
        for (int c = 0; c < 3; ++c) {
          xt[0] = x[0];
          xt[1] = x[1];
          xt[2] = x[2];
          xt[c] = x[c] + fd;
          const double qp = tet_quality_at(points, tets, t, v, xt, p.metric);
          xt[c] = x[c] - fd;
          const double qm = tet_quality_at(points, tets, t, v, xt, p.metric);
          gj[c] = (qp - qm) / (2.0 * fd);
        }
      }
      project(mode, dir, gj[0], gj[1], gj[2]);
      ++n_act;
    }
    // min-norm point of the convex hull of the gradients (Gilbert)
    double z0 = grads[0], z1 = grads[1], z2 = grads[2];
    for (int it = 0; it < 50; ++it) {
      index_t best_j = 0;
      double best_dot = kInf;
      for (index_t j = 0; j < n_act; ++j) {
        const double* gj = grads + 3 * j;
        const double dot = z0 * gj[0] + z1 * gj[1] + z2 * gj[2];
        if (dot < best_dot) {
          best_dot = dot;
          best_j = j;
        }
      }
      const double zz = z0 * z0 + z1 * z1 + z2 * z2;
      if (zz - best_dot <= 1e-12 * zz) break;
      const double* gb = grads + 3 * best_j;
      const double d0 = gb[0] - z0, d1 = gb[1] - z1, d2 = gb[2] - z2;
      const double dd = d0 * d0 + d1 * d1 + d2 * d2;
      if (dd <= 0.0) break;
      const double lam = std::min(std::max((zz - best_dot) / dd, 0.0), 1.0);
      z0 = z0 + lam * d0;
      z1 = z1 + lam * d1;
      z2 = z2 + lam * d2;
    }
    // Project the direction again: the gradients were projected, but when they
    // nearly cancel the hull's min-norm point is far shorter than they are and
    // normalising it magnifies their rounding off the plane (the numba engine
    // left points up to 1.6e-10 of the mesh size off their plane); mode 0 is a
    // no-op, so every run without a slide is unchanged.
    project(mode, dir, z0, z1, z2);
    const double norm = std::sqrt(z0 * z0 + z1 * z1 + z2 * z2);
    if (norm * scale < 1e-9) break;  // stationary: no direction raises them all
    z0 = z0 / norm;
    z1 = z1 / norm;
    z2 = z2 / norm;
    // backtracking line search on the star's minimum
    bool accepted = false;
    double trial = step;
    while (trial > 1e-5 * scale) {
      xt[0] = x[0] + trial * z0;
      xt[1] = x[1] + trial * z1;
      xt[2] = x[2] + trial * z2;
      const double qn =
          gathered_min(points, tets, indices, start, stop, v, xt, p.metric, star, qual);
      if (qn > q0 + 1e-12 && within_cap(slide, v, xt) &&
          (p.guard < 0 || gathered_min(points, tets, indices, start, stop, v, xt,
                                       p.guard, star, guard_q) >= guard_limit) &&
          keeps_window(points, tets, indices, start, stop, v, xt, p.window, window_max)) {
        x[0] = xt[0];
        x[1] = xt[1];
        x[2] = xt[2];
        q0 = qn;
        accepted = true;
        break;
      }
      trial *= 0.5;
    }
    if (!accepted) break;
    improved_any = true;
    step = std::min(2.0 * trial, 0.2 * scale);
    // qual must hold the accepted position's values for the next active set
    q0 = gathered_min(points, tets, indices, start, stop, v, x, p.metric, star, qual);
  }
  if (improved_any) {
    points[v][0] = x[0];
    points[v][1] = x[1];
    points[v][2] = x[2];
  }
  return improved_any;
}

}  // namespace

index_t optimize_vertices(Points points, Tets tets, Stars stars, Classes classes,
                          const OptimizeParams& params, const Slide& slide,
                          int threads) {
  const std::size_t max_star =
      static_cast<std::size_t>(largest_star(stars.indptr, classes.class_idx));
  std::vector<char> moved(static_cast<std::size_t>(classes.class_idx.n), 0);
  for (index_t c = 0; c + 1 < classes.class_ptr.n; ++c) {
    // within a class no two vertices share a tet: they move without seeing
    // each other, so the order (and the thread count) does not matter
    parallel_for(
        classes.class_ptr[c], classes.class_ptr[c + 1], threads,
        [&](index_t i) {
          double* scratch =
              thread_scratch<double>((5 + StarCorners::kArrays) * max_star);
          moved[static_cast<std::size_t>(i)] = optimize_vertex(
              points, tets, stars, classes.class_idx[i], params, slide, scratch,
              scratch + max_star, scratch + 4 * max_star, scratch + 5 * max_star);
        },
        kVerticesPerThread);
  }
  index_t total = 0;
  for (char m : moved) total += m;
  return total;
}

}  // namespace odt

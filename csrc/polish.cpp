// The mean polish: gradient ascent of each star's total quality under two
// floors (beyond the paper: ODT smoothing's energy is not the quality measure,
// so the final phase raises the measure's mean directly).  A step is taken only
// if the star's minimum of the metric stays at least min(its old value, floor)
// and its minimum of the guard at least min(its old value, guard_floor): with
// the floors at the mesh's current minima neither worst figure can drop.  Same
// operations in the same order as the numba kernels (optimize._mean_kernel and
// optimize._polish_vertex), bit for bit.
#include "polish.hpp"

#include <algorithm>
#include <cmath>
#include <vector>

#include "lanes.hpp"
#include "parallel.hpp"
#include "tet.hpp"

namespace odt {

index_t polish_mean(Points points, Tets tets, Stars stars, Vec<const index_t> vertices,
                    int metric, int guard, const PolishParams& p,
                    const Slide& slide) {
  const Vec<const index_t> indices = stars.indices;
  index_t moved = 0;
  double x[3], xt[3], g[3];
  for (index_t i = 0; i < vertices.n; ++i) {
    const index_t v = vertices[i];
    const index_t start = stars.indptr[v], stop = stars.indptr[v + 1];
    if (stop == start) continue;
    x[0] = points[v][0];
    x[1] = points[v][1];
    x[2] = points[v][2];
    const double scale = star_scale(points, tets, indices, start, stop, v);
    const double fd = 1e-6 * scale;
    const StarSum s = star_sum(points, tets, indices, start, stop, v, x, metric,
                               guard, true);
    double s0 = s.total;
    if (s.worst <= 0.0) continue;
    const double limit = std::min(s.worst, p.floor);
    const double guard_limit = std::min(s.worst_guard, p.guard_floor);
    const double window_max =
        p.window.on ? window_limit(
                          star_window(points, tets, indices, start, stop, v, x, p.window))
                    : 0.0;
    double step = 0.05 * scale;
    bool improved = false;
    for (int it = 0; it < p.max_steps; ++it) {
      for (int c = 0; c < 3; ++c) {  // forward differences of the total
        xt[0] = x[0];
        xt[1] = x[1];
        xt[2] = x[2];
        xt[c] = x[c] + fd;
        const double sp =
            star_sum(points, tets, indices, start, stop, v, xt, metric, guard, false)
                .total;
        g[c] = (sp - s0) / fd;
      }
      project(slide.mode[v], slide.direction[v], g[0], g[1], g[2]);
      const double norm = std::sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2]);
      if (norm * scale < 1e-9) break;
      double trial = step;
      bool accepted = false;
      while (trial > 1e-4 * scale) {
        for (int c = 0; c < 3; ++c) xt[c] = x[c] + trial * g[c] / norm;
        const StarSum n =
            star_sum(points, tets, indices, start, stop, v, xt, metric, guard, true);
        if (n.total > s0 + 1e-12 && n.worst >= limit && n.worst_guard >= guard_limit &&
            within_cap(slide, v, xt) &&
            keeps_window(points, tets, indices, start, stop, v, xt, p.window,
                         window_max)) {
          x[0] = xt[0];
          x[1] = xt[1];
          x[2] = xt[2];
          s0 = n.total;
          accepted = true;
          break;
        }
        trial *= 0.5;
      }
      if (!accepted) break;
      improved = true;
      step = std::min(2.0 * trial, 0.2 * scale);
    }
    if (improved) {
      points[v][0] = x[0];
      points[v][1] = x[1];
      points[v][2] = x[2];
      ++moved;
    }
  }
  return moved;
}

namespace {

// The link triangles of a star, coordinates by component (a, b, c: 9 arrays of
// n), and what stays fixed while the vertex moves: the far face's doubled area
// and its square, the link's squared edges.  The loops over a star then run
// over plain arrays (lanes.hpp), lane by lane the same operations as the
// scalar helpers of tet.hpp, so the same bits.
struct LinkCoords {
  static constexpr int kArrays = 14;  // doubles per link triangle
  double* c[9];
  double* far;
  double* far2;                 // doubled_area2(a, b, c)
  double* bc2, *ac2, *ab2;     // edge_length2(b, c), (a, c), (a, b)
  // buf: kArrays n doubles
  void gather(Points points, const index_t* link, index_t n, double* buf) {
    for (int r = 0; r < 9; ++r) c[r] = buf + r * n;
    far = buf + 9 * n;
    far2 = buf + 10 * n;
    bc2 = buf + 11 * n;
    ac2 = buf + 12 * n;
    ab2 = buf + 13 * n;
    for (index_t j = 0; j < n; ++j) {
      const double* p[3];
      for (int v = 0; v < 3; ++v) {
        p[v] = points[link[3 * j + v]];
        c[3 * v][j] = p[v][0];
        c[3 * v + 1][j] = p[v][1];
        c[3 * v + 2][j] = p[v][2];
      }
      far[j] = far_face_area(p[0], p[1], p[2]);
      far2[j] = doubled_area2(p[0], p[1], p[2]);
      bc2[j] = edge_length2(p[1], p[2]);
      ac2[j] = edge_length2(p[0], p[2]);
      ab2[j] = edge_length2(p[0], p[1]);
    }
  }
};

// q[j]: the radius ratio of (x, a_j, b_j, c_j), -1 where it is inverted or flat
// (radius_ratio_given_far over the gathered link).
ODT_LANES
void trial_rhos(const double* x, const LinkCoords& L, index_t n, double* __restrict q) {
  for (index_t j = 0; j < n; ++j) {
    const double a[3] = {L.c[0][j], L.c[1][j], L.c[2][j]};
    const double b[3] = {L.c[3][j], L.c[4][j], L.c[5][j]};
    const double c[3] = {L.c[6][j], L.c[7][j], L.c[8][j]};
    double d;
    const double r = radius_ratio_given_far(x, a, b, c, L.far[j], d);
    q[j] = d <= 0.0 ? -1.0 : r;
  }
}

// q[j] and (gx, gy, gz)[j]: rho_and_gradient of (x, a_j, b_j, c_j).
ODT_LANES
void rho_gradients(const double* x, const LinkCoords& L, index_t n, double* __restrict q,
                   double* __restrict gx, double* __restrict gy, double* __restrict gz) {
  for (index_t j = 0; j < n; ++j) {
    const double a[3] = {L.c[0][j], L.c[1][j], L.c[2][j]};
    const double b[3] = {L.c[3][j], L.c[4][j], L.c[5][j]};
    const double c[3] = {L.c[6][j], L.c[7][j], L.c[8][j]};
    double g[3];
    q[j] = rho_and_gradient(x, a, b, c, g);
    gx[j] = g[0];
    gy[j] = g[1];
    gz[j] = g[2];
  }
}

// verdict[j]: min_sine_at_least(x, a_j, b_j, c_j, g) for g > 0 by the same
// squares, 1 or 0; 2 where x a_j b_j c_j is not positive, for which
// min_sine_at_least asks corner_min_sine (the caller does).
ODT_LANES
void sine_verdicts(const double* x, const LinkCoords& L, index_t n, double g,
                   double* __restrict verdict) {
  const double t = sine_squares_limit(g);
  const double* __restrict far2 = L.far2;
  const double* __restrict bc2 = L.bc2;
  const double* __restrict ac2 = L.ac2;
  const double* __restrict ab2 = L.ab2;
  for (index_t j = 0; j < n; ++j) {
    const double a[3] = {L.c[0][j], L.c[1][j], L.c[2][j]};
    const double b[3] = {L.c[3][j], L.c[4][j], L.c[5][j]};
    const double c[3] = {L.c[6][j], L.c[7][j], L.c[8][j]};
    const double vol6 = corner_volume6(x, a, b, c);
    const bool at_least = sine_squares_at_least(
        vol6, t, far2[j], doubled_area2(x, b, c), doubled_area2(x, a, c),
        doubled_area2(x, a, b), bc2[j], ac2[j], ab2[j], edge_length2(x, c),
        edge_length2(x, b), edge_length2(x, a));
    verdict[j] = !(vol6 > 0.0) ? 2.0 : (at_least ? 1.0 : 0.0);
  }
}

// da[j], db[j], dc[j]: the distances from v to a_j, b_j, c_j.
ODT_LANES
void link_distances(const double* v, const LinkCoords& L, index_t n,
                    double* __restrict da, double* __restrict db,
                    double* __restrict dc) {
  double* const out[3] = {da, db, dc};
  for (int e = 0; e < 3; ++e) {
    const double* __restrict px = L.c[3 * e];
    const double* __restrict py = L.c[3 * e + 1];
    const double* __restrict pz = L.c[3 * e + 2];
    double* __restrict o = out[e];
    for (index_t j = 0; j < n; ++j) {
      o[j] = std::sqrt((px[j] - v[0]) * (px[j] - v[0]) + (py[j] - v[1]) * (py[j] - v[1]) +
                       (pz[j] - v[2]) * (pz[j] - v[2]));
    }
  }
}

// Total of q over the star, in star order, and the gradient's likewise.
double star_total(const double* q, const double* gx, const double* gy, const double* gz,
                  index_t n, double* g) {
  double total = 0.0;
  g[0] = g[1] = g[2] = 0.0;
  for (index_t j = 0; j < n; ++j) {
    total += q[j];
    g[0] += gx[j];
    g[1] += gy[j];
    g[2] += gz[j];
  }
  return total;
}

// One vertex of the polish: the radius-ratio case of polish_mean, with the
// analytic gradient (one pass per step instead of three) and the dihedral-sine
// guard evaluated only for a step that passes the rest.  link and work are
// scratch of at least 3 x and kWork x the star's size.
constexpr int kWork = LinkCoords::kArrays + 4;
bool polish_vertex(Points points, Tets tets, Stars stars, index_t v,
                   const PolishParams& p, const Slide& slide, index_t* link,
                   double* work) {
  const index_t start = stars.indptr[v];
  const index_t n = stars.indptr[v + 1] - start;
  if (n == 0) return false;
  const double* pv = points[v];
  for (index_t j = 0; j < n; ++j) {
    const index_t t = stars.indices[start + j];
    int k = 0;
    while (tets[t][k] != v) ++k;
    index_t* l = link + 3 * j;
    others_of(tets, t, k, l[0], l[1], l[2]);
  }
  LinkCoords coords;  // every trial's radius ratios read these
  coords.gather(points, link, n, work);
  double* q = work + LinkCoords::kArrays * n;  // a trial's radius ratios, verdicts
  double* gx = q + n;
  double* gy = gx + n;
  double* gz = gy + n;
  // the star's scale: its mean edge from v, summed in star order
  link_distances(pv, coords, n, gx, gy, gz);
  double scale = 0.0;
  for (index_t j = 0; j < n; ++j) {
    scale += gx[j];
    scale += gy[j];
    scale += gz[j];
  }
  scale /= static_cast<double>(3 * n);
  double x[3] = {pv[0], pv[1], pv[2]};
  double xt[3], g[3];
  rho_gradients(x, coords, n, q, gx, gy, gz);
  double total = star_total(q, gx, gy, gz, n, g);
  double worst = kInf;
  for (index_t j = 0; j < n; ++j) worst = std::min(worst, q[j]);
  if (worst <= 0.0) return false;
  // guard_limit = min(the star's smallest sine, guard_floor): the sine itself
  // only of tets below the floor (in a polished mesh, hardly any).  A tet at
  // least at the floor by the squares is at least at any lower limit (they
  // are monotone in it), so only the others are tested in turn.
  double guard_limit = p.guard_floor;
  const bool by_verdicts = guard_limit > 0.0;
  if (by_verdicts) sine_verdicts(x, coords, n, guard_limit, q);
  for (index_t j = 0; j < n; ++j) {
    if (by_verdicts && q[j] == 1.0) continue;
    const double* pa = points[link[3 * j]];
    const double* pb = points[link[3 * j + 1]];
    const double* pc = points[link[3 * j + 2]];
    if (!min_sine_at_least(x, pa, pb, pc, guard_limit)) {
      guard_limit = std::min(guard_limit, corner_min_sine(x, pa, pb, pc));
    }
  }
  const double limit = std::min(worst, p.floor);
  auto corners = [link](index_t j, index_t& a, index_t& b, index_t& c) {
    a = link[3 * j];
    b = link[3 * j + 1];
    c = link[3 * j + 2];
  };
  const double window_max =
      p.window.on ? window_limit(link_excess(p.window, points, x, n, corners)) : 0.0;
  const int mode = slide.mode[v];
  const double* dir = slide.direction[v];
  // whether every tet keeps its sine at least guard_limit at xt
  auto guard_holds = [&](const double* at) {
    if (!(guard_limit > 0.0)) {
      for (index_t j = 0; j < n; ++j) {
        const index_t* l = link + 3 * j;
        if (!min_sine_at_least(at, points[l[0]], points[l[1]], points[l[2]],
                               guard_limit)) {
          return false;
        }
      }
      return true;
    }
    sine_verdicts(at, coords, n, guard_limit, q);
    for (index_t j = 0; j < n; ++j) {
      if (q[j] == 1.0) continue;
      if (q[j] == 0.0) return false;
      const index_t* l = link + 3 * j;
      if (!(corner_min_sine(at, points[l[0]], points[l[1]], points[l[2]]) >=
            guard_limit)) {
        return false;
      }
    }
    return true;
  };
  double step = 0.05 * scale;
  bool improved = false;
  for (int it = 0; it < p.max_steps; ++it) {
    project(mode, dir, g[0], g[1], g[2]);
    const double norm = std::sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2]);
    if (norm * scale < 1e-9) break;
    double trial = step;
    bool accepted = false;
    while (trial > 1e-4 * scale) {
      for (int c = 0; c < 3; ++c) xt[c] = x[c] + trial * g[c] / norm;
      double new_total = 0.0, new_worst = kInf;
      trial_rhos(xt, coords, n, q);
      for (index_t j = 0; j < n; ++j) {  // in star order, as ever
        new_total += q[j];
        new_worst = std::min(new_worst, q[j]);
      }
      bool ok = new_total > total + 1e-12 && new_worst >= limit &&
                within_cap(slide, v, xt) && guard_holds(xt);
      ok = ok && (!p.window.on ||
                  link_excess(p.window, points, xt, n, corners, window_max) <= window_max);
      if (ok) {
        x[0] = xt[0];
        x[1] = xt[1];
        x[2] = xt[2];
        accepted = true;
        break;
      }
      trial *= 0.5;
    }
    if (!accepted) break;
    improved = true;
    step = std::min(2.0 * trial, 0.2 * scale);
    // the next step's gradient (none after the last step)
    if (it + 1 < p.max_steps) {
      rho_gradients(x, coords, n, q, gx, gy, gz);
      total = star_total(q, gx, gy, gz, n, g);
    }
  }
  if (improved) {
    points[v][0] = x[0];
    points[v][1] = x[1];
    points[v][2] = x[2];
  }
  return improved;
}

}  // namespace

index_t polish_rho(Points points, Tets tets, Stars stars, Classes classes,
                   const PolishParams& params, const Slide& slide, int threads) {
  const std::size_t max_star =
      static_cast<std::size_t>(largest_star(stars.indptr, classes.class_idx));
  std::vector<char> moved(static_cast<std::size_t>(classes.class_idx.n), 0);
  for (index_t c = 0; c + 1 < classes.class_ptr.n; ++c) {
    // within a class no two vertices share a tet: they move without seeing
    // each other, so the order (and the thread count) does not matter
    parallel_for(
        classes.class_ptr[c], classes.class_ptr[c + 1], threads,
        [&](index_t i) {
          index_t* link = thread_scratch<index_t>(3 * max_star);
          // the gathered link and a trial's figures (kWork per tet)
          double* work = thread_scratch<double>(kWork * max_star);
          moved[static_cast<std::size_t>(i)] = polish_vertex(
              points, tets, stars, classes.class_idx[i], params, slide, link, work);
        },
        kVerticesPerThread);
  }
  index_t total = 0;
  for (char m : moved) total += m;
  return total;
}

}  // namespace odt

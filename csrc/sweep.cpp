// ODT smoothing, the paper's section 3.1.
//
// Formula (5) (Alliez et al. 2005; Chen & Xu 2004) is the minimiser of the
// local energy (4), which is quadratic in x_i:
//
//   x_i* = x_i - 1 / (2 |Omega_i|) sum_j grad|T_j| sum_{k in T_j, k != i} |x_i - x_k|^2
//
// With a density rho_j per tet the energy is E(y) = sum_j rho_j e_j(y),
// e_j = int_{T_j} (u_I - u) dx = |T_j|(y) L_j(y) / 20 for u = |x|^2 (L_j the sum
// of the squared edge lengths of T_j).  It is cubic in y (the volumes are linear,
// L quadratic); for constant rho its cubic part cancels (sum_j grad|T_j| = 0 on a
// closed star) and one Newton step from x_i is formula (5) exactly.  For varying
// rho the kernel takes Newton steps on E until the step is negligible (the cubic
// part is small where the density varies smoothly); see docs/method.md, "Sizes".
#include "sweep.hpp"

#include <cmath>
#include <limits>
#include <vector>

#include "lanes.hpp"
#include "parallel.hpp"
#include "prefetch.hpp"
#include "tet.hpp"

namespace odt {
namespace {

// A move shortened for the guard is retried at 1/2, 1/4, 1/8 of its step.
constexpr int GUARD_SHORTENINGS = 3;
// A move is legal when every star tet keeps at least this fraction of the cube of
// its longest edge as volume (odt.py's VOLUME_EPS).
constexpr double VOLUME_EPS = 1e-12;
constexpr int NEWTON_STEPS = 8;

struct Link {
  index_t a, b, c;
};

// A vertex's link, its coordinates by component and scratch for the lane
// loops (lanes.hpp), one per thread.
struct Scratch {
  std::vector<Link> link;
  std::vector<double> rho;
  std::vector<double> buf;
  index_t n = 0;
  // c[0..9): a, b, c by component; t: per lane figures (formula (5)'s four
  // terms, or the legality flag and the radius ratio)
  static constexpr int kTerms = 4;
  double* c[9];
  double* t[kTerms];
};

// Fill s.link[0..n) for vertex v and gather its coordinates; n = star size.
void gather_link(Points points, Tets tets, Vec<const index_t> indptr,
                 Vec<const index_t> indices, index_t v, Scratch& s) {
  const index_t start = indptr[v], n = indptr[v + 1] - start;
  s.n = n;
  if (static_cast<index_t>(s.link.size()) < n) s.link.resize(static_cast<std::size_t>(n));
  constexpr int arrays = 9 + Scratch::kTerms;
  if (static_cast<index_t>(s.buf.size()) < arrays * n)
    s.buf.resize(static_cast<std::size_t>(arrays * n));
  double* buf = s.buf.data();
  for (int r = 0; r < 9; ++r) s.c[r] = buf + r * n;
  for (int r = 0; r < Scratch::kTerms; ++r) s.t[r] = buf + (9 + r) * n;
  for (index_t j = 0; j < n; ++j) {
    const index_t t = indices[start + j];
    int k = 0;
    while (tets[t][k] != v) ++k;
    Link& l = s.link[static_cast<std::size_t>(j)];
    others_of(tets, t, k, l.a, l.b, l.c);
    const double* p[3] = {points[l.a], points[l.b], points[l.c]};
    for (int e = 0; e < 3; ++e) {
      s.c[3 * e][j] = p[e][0];
      s.c[3 * e + 1][j] = p[e][1];
      s.c[3 * e + 2][j] = p[e][2];
    }
  }
}

// The lane loops take every array as its own restrict parameter: GCC proves
// them apart only so (else it wants more run-time alias checks than it makes).
#define ODT_LINK_ARGS                                                              \
  const double* __restrict c0, const double* __restrict c1,                        \
      const double* __restrict c2, const double* __restrict c3,                    \
      const double* __restrict c4, const double* __restrict c5,                    \
      const double* __restrict c6, const double* __restrict c7,                    \
      const double* __restrict c8
#define ODT_LINK_OF(s) \
  s.c[0], s.c[1], s.c[2], s.c[3], s.c[4], s.c[5], s.c[6], s.c[7], s.c[8]

// Formula (5)'s terms per link triangle: the volume / 6 and the gradient's.
ODT_LANES
void uniform_terms(const double* x, index_t n, ODT_LINK_ARGS, double* __restrict om,
                   double* __restrict tx, double* __restrict ty, double* __restrict tz) {
  const double vx = x[0], vy = x[1], vz = x[2];
  for (index_t j = 0; j < n; ++j) {
    const double ax = c0[j] - vx, ay = c1[j] - vy, az = c2[j] - vz;
    const double bx = c3[j] - vx, by = c4[j] - vy, bz = c5[j] - vz;
    const double cx = c6[j] - vx, cy = c7[j] - vy, cz = c8[j] - vz;
    om[j] = (ax * (by * cz - bz * cy) - ay * (bx * cz - bz * cx) +
             az * (bx * cy - by * cx)) /
            6.0;
    // grad_v V = -(b - a) x (c - a) / 6: away from face (a, b, c)
    const double ux = bx - ax, uy = by - ay, uz = bz - az;
    const double wx = cx - ax, wy = cy - ay, wz = cz - az;
    double sq = ax * ax + ay * ay + az * az + bx * bx + by * by + bz * bz;
    sq += cx * cx + cy * cy + cz * cz;
    tx[j] = (uz * wy - uy * wz) * sq / 6.0;
    ty[j] = (ux * wz - uz * wx) * sq / 6.0;
    tz[j] = (uy * wx - ux * wy) * sq / 6.0;
  }
}

// Formula (5)'s step d (relative to x) and the star's bounding box relative to
// x; false when the star has no positive volume.  The arithmetic of odt.py's
// _sweep_vertex, in its order (the sums run over the lanes' terms in star
// order).
bool uniform_step(const double* x, Scratch& s, double d[3], double lo[3], double hi[3]) {
  double* const* t = s.t;
  uniform_terms(x, s.n, ODT_LINK_OF(s), t[0], t[1], t[2], t[3]);
  const double vx = x[0], vy = x[1], vz = x[2];
  double omega = 0.0, gx = 0.0, gy = 0.0, gz = 0.0;
  for (int c = 0; c < 3; ++c) {
    lo[c] = std::numeric_limits<double>::infinity();
    hi[c] = -std::numeric_limits<double>::infinity();
  }
  double* const* c = s.c;
  for (index_t j = 0; j < s.n; ++j) {
    omega += t[0][j];
    gx += t[1][j];
    gy += t[2][j];
    gz += t[3][j];
    const double ax = c[0][j] - vx, ay = c[1][j] - vy, az = c[2][j] - vz;
    const double bx = c[3][j] - vx, by = c[4][j] - vy, bz = c[5][j] - vz;
    const double cx = c[6][j] - vx, cy = c[7][j] - vy, cz = c[8][j] - vz;
    lo[0] = std::min(lo[0], std::min(ax, std::min(bx, cx)));
    hi[0] = std::max(hi[0], std::max(ax, std::max(bx, cx)));
    lo[1] = std::min(lo[1], std::min(ay, std::min(by, cy)));
    hi[1] = std::max(hi[1], std::max(ay, std::max(by, cy)));
    lo[2] = std::min(lo[2], std::min(az, std::min(bz, cz)));
    hi[2] = std::max(hi[2], std::max(az, std::max(bz, cz)));
  }
  if (!(omega > 0.0)) return false;
  d[0] = -gx / (2.0 * omega);
  d[1] = -gy / (2.0 * omega);
  d[2] = -gz / (2.0 * omega);
  return true;
}

// At y: ok[j] = 1 where tet (y, a_j, b_j, c_j) is legal (six times its volume
// above 6 VOLUME_EPS l^3, l its longest edge), else 0; with Rho, its radius
// ratio into q[j].
template <bool Rho>
__attribute__((always_inline)) inline void legal_loop(const double* y, index_t n, ODT_LINK_ARGS, double* __restrict ok,
                       double* __restrict q) {
  for (index_t j = 0; j < n; ++j) {
    const double a[3] = {c0[j], c1[j], c2[j]};
    const double b[3] = {c3[j], c4[j], c5[j]};
    const double cc[3] = {c6[j], c7[j], c8[j]};
    const double vol6 = corner_volume6(y, a, b, cc);
    const double l2 = longest_edge2(y, a, b, cc);
    ok[j] = vol6 <= 6.0 * VOLUME_EPS * (l2 * std::sqrt(l2)) ? 0.0 : 1.0;  // l^3
    if constexpr (Rho) q[j] = corner_radius_ratio(y, a, b, cc);
  }
}

ODT_LANES
void legal_lanes_rho(const double* y, index_t n, ODT_LINK_ARGS, double* __restrict ok,
                     double* __restrict q) {
  legal_loop<true>(y, n, c0, c1, c2, c3, c4, c5, c6, c7, c8, ok, q);
}

ODT_LANES
void legal_lanes_only(const double* y, index_t n, ODT_LINK_ARGS, double* __restrict ok) {
  legal_loop<false>(y, n, c0, c1, c2, c3, c4, c5, c6, c7, c8, ok, nullptr);
}

// t[0][j]: whether the link's tet j is legal at y; with rho, t[1][j] its
// radius ratio there.
void legal_lanes(const double* y, Scratch& s, bool rho) {
  if (rho) {
    legal_lanes_rho(y, s.n, ODT_LINK_OF(s), s.t[0], s.t[1]);
  } else {
    legal_lanes_only(y, s.n, ODT_LINK_OF(s), s.t[0]);
  }
}

// Gradient and Hessian of E(y) = sum_j rho_j |T_j|(y) L_j(y) / 20 at y = x + d
// (coordinates relative to x, so the numbers stay small); returns E.
double weighted_energy(Points points, const std::vector<Link>& link, index_t n,
                       const double* x, const double* rho, const double d[3],
                       double g[3], double h[6]) {
  double e = 0.0;
  for (int c = 0; c < 3; ++c) g[c] = 0.0;
  for (int c = 0; c < 6; ++c) h[c] = 0.0;
  for (index_t j = 0; j < n; ++j) {
    const Link& l = link[static_cast<std::size_t>(j)];
    double p[3][3];
    for (int c = 0; c < 3; ++c) {
      p[0][c] = points[l.a][c] - x[c] - d[c];
      p[1][c] = points[l.b][c] - x[c] - d[c];
      p[2][c] = points[l.c][c] - x[c] - d[c];
    }
    // volume of (y, a, b, c) with y at the origin, and its gradient in y
    const double* a = p[0];
    const double* b = p[1];
    const double* cc = p[2];
    const double vol = (a[0] * (b[1] * cc[2] - b[2] * cc[1]) -
                        a[1] * (b[0] * cc[2] - b[2] * cc[0]) +
                        a[2] * (b[0] * cc[1] - b[1] * cc[0])) /
                       6.0;
    const double ux = b[0] - a[0], uy = b[1] - a[1], uz = b[2] - a[2];
    const double wx = cc[0] - a[0], wy = cc[1] - a[1], wz = cc[2] - a[2];
    const double gv[3] = {(uz * wy - uy * wz) / 6.0, (ux * wz - uz * wx) / 6.0,
                          (uy * wx - ux * wy) / 6.0};
    // L = |a|^2 + |b|^2 + |c|^2 + |a-b|^2 + |b-c|^2 + |c-a|^2; dL/dy = -2 (a+b+c)
    double len2 = 0.0, sum[3];
    for (int c = 0; c < 3; ++c) {
      sum[c] = a[c] + b[c] + cc[c];
      len2 += a[c] * a[c] + b[c] * b[c] + cc[c] * cc[c];
      len2 += (a[c] - b[c]) * (a[c] - b[c]) + (b[c] - cc[c]) * (b[c] - cc[c]) +
              (cc[c] - a[c]) * (cc[c] - a[c]);
    }
    const double w = rho[j] / 20.0;
    e += w * vol * len2;
    double dl[3];
    for (int c = 0; c < 3; ++c) {
      dl[c] = -2.0 * sum[c];
      g[c] += w * (gv[c] * len2 + vol * dl[c]);
    }
    // Hessian: gv dl^T + dl gv^T + 6 vol I (gv is constant in y)
    h[0] += w * (2.0 * gv[0] * dl[0] + 6.0 * vol);
    h[1] += w * (gv[0] * dl[1] + dl[0] * gv[1]);
    h[2] += w * (gv[0] * dl[2] + dl[0] * gv[2]);
    h[3] += w * (2.0 * gv[1] * dl[1] + 6.0 * vol);
    h[4] += w * (gv[1] * dl[2] + dl[1] * gv[2]);
    h[5] += w * (2.0 * gv[2] * dl[2] + 6.0 * vol);
  }
  return e;
}

// Solve the symmetric 3x3 system H s = r by Cholesky; false if H is not
// positive definite.
bool solve_spd(const double h[6], const double r[3], double s[3]) {
  const double l00 = h[0];
  if (!(l00 > 0.0)) return false;
  const double a = std::sqrt(l00);
  const double l10 = h[1] / a, l20 = h[2] / a;
  const double d1 = h[3] - l10 * l10;
  if (!(d1 > 0.0)) return false;
  const double b = std::sqrt(d1);
  const double l21 = (h[4] - l20 * l10) / b;
  const double d2 = h[5] - l20 * l20 - l21 * l21;
  if (!(d2 > 0.0)) return false;
  const double c = std::sqrt(d2);
  const double y0 = r[0] / a, y1 = (r[1] - l10 * y0) / b, y2 = (r[2] - l20 * y0 - l21 * y1) / c;
  s[2] = y2 / c;
  s[1] = (y1 - l21 * s[2]) / b;
  s[0] = (y0 - l10 * s[1] - l20 * s[2]) / a;
  return true;
}

// The weighted minimiser's step d (relative to x) by Newton's method from x;
// false when the star has no positive volume or the first Hessian is not
// positive definite.  Also the box as uniform_step gives it.
bool weighted_step(Points points, Scratch& sc, const double* x, const double* rho,
                   double d[3], double lo[3], double hi[3]) {
  const std::vector<Link>& link = sc.link;
  const index_t n = sc.n;
  if (!uniform_step(x, sc, d, lo, hi)) return false;  // the box
  double scale2 = 0.0;
  for (int c = 0; c < 3; ++c) scale2 = std::max(scale2, (hi[c] - lo[c]) * (hi[c] - lo[c]));
  d[0] = d[1] = d[2] = 0.0;
  for (int it = 0; it < NEWTON_STEPS; ++it) {
    double g[3], h[6], s[3];
    weighted_energy(points, link, n, x, rho, d, g, h);
    if (!solve_spd(h, g, s)) return it > 0;
    double step2 = 0.0;
    for (int c = 0; c < 3; ++c) {
      d[c] -= s[c];
      step2 += s[c] * s[c];
    }
    if (step2 <= 1e-24 * scale2) break;
  }
  return std::isfinite(d[0]) && std::isfinite(d[1]) && std::isfinite(d[2]);
}

// The ODT step of vertex v (relative to x) and its star's box: formula (5)
// when density is empty, else the weighted minimiser; false when the vertex
// stays.  sc is the caller's scratch; it gets v's link.
bool vertex_step(Points points, Tets tets, Vec<const index_t> indptr,
                 Vec<const index_t> indices, Vec<const double> density, index_t v,
                 Scratch& sc, double d[3], double lo[3], double hi[3]) {
  gather_link(points, tets, indptr, indices, v, sc);
  const double* x = points[v];
  if (density.n == 0) return uniform_step(x, sc, d, lo, hi);
  const index_t n = sc.n;
  std::vector<double>& rho = sc.rho;
  if (static_cast<index_t>(rho.size()) < n) rho.resize(static_cast<std::size_t>(n));
  const index_t start = indptr[v];
  for (index_t j = 0; j < n; ++j) rho[static_cast<std::size_t>(j)] = density[indices[start + j]];
  return weighted_step(points, sc, x, rho.data(), d, lo, hi);
}

// One vertex: its step, the container test, volumes, optional guard (odt.py's
// _sweep_vertex).  Moves points[v] in place when legal; returns the outcome.
std::int8_t sweep_vertex(Points points, Tets tets, Vec<const index_t> indptr,
                         Vec<const index_t> indices, Vec<const double> density,
                         index_t v, const SweepOptions& opts, Scratch& sc) {
  double d[3], lo[3], hi[3];
  if (!vertex_step(points, tets, indptr, indices, density, v, sc, d, lo, hi))
    return STAYED;
  const index_t n = sc.n;
  const std::vector<Link>& link = sc.link;
  double* x = points[v];
  const double vx = x[0], vy = x[1], vz = x[2];
  // step 2a: the container (bounding box of the star's outer vertices)
  if (!(lo[0] <= d[0] && d[0] <= hi[0] && lo[1] <= d[1] && d[1] <= hi[1] &&
        lo[2] <= d[2] && d[2] <= hi[2]))
    return ILLEGAL;
  // step 2b: signed volumes at x*, and the guard on the star's worst quality; a
  // guarded move is shortened (1/2, 1/4, 1/8 of the step) before it is refused
  double q_before = std::numeric_limits<double>::infinity();
  if (opts.use_guard) {
    const double here[3] = {vx, vy, vz};
    legal_lanes(here, sc, true);
    for (index_t j = 0; j < n; ++j) q_before = std::min(q_before, sc.t[1][j]);
  }
  auto corners = [&link](index_t j, index_t& a, index_t& b, index_t& c) {
    const Link& l = link[static_cast<std::size_t>(j)];
    a = l.a;
    b = l.b;
    c = l.c;
  };
  const double window_max =
      opts.window.on ? window_limit(link_excess(opts.window, points, x, n, corners))
                     : 0.0;
  double frac = 1.0;
  double x_new[3];
  for (int attempt = 0; attempt <= GUARD_SHORTENINGS; ++attempt) {
    x_new[0] = vx + frac * d[0];
    x_new[1] = vy + frac * d[1];
    x_new[2] = vz + frac * d[2];
    double q_after = std::numeric_limits<double>::infinity();
    legal_lanes(x_new, sc, opts.use_guard);
    bool legal = true;
    for (index_t j = 0; j < n; ++j) {
      if (sc.t[0][j] == 0.0) {
        if (attempt == 0) return ILLEGAL;
        q_after = -1.0;
        legal = false;
        break;
      }
      if (opts.use_guard) q_after = std::min(q_after, sc.t[1][j]);
    }
    const bool ok =
        legal && (!opts.use_guard || q_after >= std::min(q_before, opts.guard)) &&
        (!opts.window.on ||
         link_excess(opts.window, points, x_new, n, corners, window_max) <= window_max);
    if (ok) {
      x[0] = x_new[0];
      x[1] = x_new[1];
      x[2] = x_new[2];
      return MOVED;
    }
    frac *= 0.5;
  }
  return GUARDED;
}

}  // namespace

void odt_sweep(Points points, Tets tets, Vec<const index_t> indptr,
               Vec<const index_t> indices, Vec<const index_t> class_ptr,
               Vec<const index_t> class_idx, Vec<const double> density,
               const SweepOptions& opts, Vec<std::int8_t> outcome) {
  for (index_t c = 0; c + 1 < class_ptr.n; ++c) {
    // no two vertices of a class share a tet: a class moves in parallel with
    // the result of one vertex after the other
    parallel_for(
        class_ptr[c], class_ptr[c + 1], opts.threads,
        [&](index_t i) {
          thread_local Scratch sc;
          prefetch_ahead(points, tets, indptr, indices, class_idx, i, class_ptr[c + 1]);
          outcome[i] =
              sweep_vertex(points, tets, indptr, indices, density, class_idx[i], opts, sc);
        },
        256);
  }
}

void odt_targets(Points points, Tets tets, Vec<const index_t> indptr,
                 Vec<const index_t> indices, Vec<const double> density,
                 Vec<const index_t> vertex_idx, double* out, int threads) {
  parallel_for(
      0, vertex_idx.n, threads,
      [&](index_t i) {
        thread_local Scratch sc;
        const index_t v = vertex_idx[i];
        double d[3] = {0.0, 0.0, 0.0}, lo[3], hi[3];
        const bool ok = vertex_step(points, tets, indptr, indices, density, v, sc, d, lo, hi);
        for (int c = 0; c < 3; ++c) out[3 * i + c] = points[v][c] + (ok ? d[c] : 0.0);
      },
      256);
}

}  // namespace odt

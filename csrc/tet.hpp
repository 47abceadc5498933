// Per-tet figures of one tet given by its four corners (the numba helpers of
// kernels.py), inline so every kernel evaluates a star without allocating.
// The vectorised numpy versions in odt_cli/engine/quality.py are the reference
// they are tested against.  Same operations in the same order as the numba
// code, so the results agree bit for bit (no -ffast-math, no FMA contraction).
#pragma once

#include <algorithm>
#include <cmath>

#include "arrays.hpp"

namespace odt {

// Metric ids (kernels.METRIC_IDS): radius ratio, dihedral (min sine),
// mean ratio, combined (the worse of radius ratio and min sine).
enum Metric : int { RADIUS_RATIO = 0, DIHEDRAL = 1, MEAN_RATIO = 2, COMBINED = 3 };

// Six times the signed volume of (p0, p1, p2, p3).
inline double corner_volume6(const double* p0, const double* p1, const double* p2,
                             const double* p3) {
  const double ax = p1[0] - p0[0], ay = p1[1] - p0[1], az = p1[2] - p0[2];
  const double bx = p2[0] - p0[0], by = p2[1] - p0[1], bz = p2[2] - p0[2];
  const double cx = p3[0] - p0[0], cy = p3[1] - p0[1], cz = p3[2] - p0[2];
  return ax * (by * cz - bz * cy) - ay * (bx * cz - bz * cx) + az * (bx * cy - by * cx);
}

// rho = 3 D^2 / (S |N|) as in quality.radius_ratios; 0 if flat; at most 1.
// d gets D, six times the signed volume: corner_volume6's value bit for bit
// (the same products, one of them negated exactly), so a caller that needs
// the orientation too computes no second volume.
// Twice the area of the face p1 p2 p3, the one opposite p0 (the last of
// radius_ratio_and_volume's four, which a vertex's moves never change).
inline double far_face_area(const double* p1, const double* p2, const double* p3) {
  const double ux = p2[0] - p1[0], uy = p2[1] - p1[1], uz = p2[2] - p1[2];
  const double vx = p3[0] - p1[0], vy = p3[1] - p1[1], vz = p3[2] - p1[2];
  const double fx = uy * vz - uz * vy, fy = uz * vx - ux * vz, fz = ux * vy - uy * vx;
  return std::sqrt(fx * fx + fy * fy + fz * fz);
}

// radius_ratio_and_volume with far = far_face_area(p1, p2, p3) given: the same
// operations in the same order, so the same bits.
inline double radius_ratio_given_far(const double* p0, const double* p1,
                                     const double* p2, const double* p3, double far,
                                     double& d) {
  const double ax = p1[0] - p0[0], ay = p1[1] - p0[1], az = p1[2] - p0[2];
  const double bx = p2[0] - p0[0], by = p2[1] - p0[1], bz = p2[2] - p0[2];
  const double cx = p3[0] - p0[0], cy = p3[1] - p0[1], cz = p3[2] - p0[2];
  const double bcx = by * cz - bz * cy, bcy = bz * cx - bx * cz, bcz = bx * cy - by * cx;
  const double cax = cy * az - cz * ay, cay = cz * ax - cx * az, caz = cx * ay - cy * ax;
  const double abx = ay * bz - az * by, aby = az * bx - ax * bz, abz = ax * by - ay * bx;
  d = ax * bcx + ay * bcy + az * bcz;
  const double la = ax * ax + ay * ay + az * az;
  const double lb = bx * bx + by * by + bz * bz;
  const double lc = cx * cx + cy * cy + cz * cz;
  const double nx = la * bcx + lb * cax + lc * abx;
  const double ny = la * bcy + lb * cay + lc * aby;
  const double nz = la * bcz + lb * caz + lc * abz;
  // doubled face areas: the three at p0 are |ab|, |bc|, |ca|; then the far one
  const double s = 0.5 * (std::sqrt(abx * abx + aby * aby + abz * abz) +
                          std::sqrt(bcx * bcx + bcy * bcy + bcz * bcz) +
                          std::sqrt(cax * cax + cay * cay + caz * caz) + far);
  const double denom = s * std::sqrt(nx * nx + ny * ny + nz * nz);
  const double rho = 3.0 * d * d / denom;
  // a select, not an early return: a loop over tets calling this vectorises
  // (the polish's trials; -fno-trapping-math lets the division run regardless)
  return denom <= 0.0 ? 0.0 : std::min(rho, 1.0);
}

inline double radius_ratio_and_volume(const double* p0, const double* p1,
                                      const double* p2, const double* p3, double& d) {
  return radius_ratio_given_far(p0, p1, p2, p3, far_face_area(p1, p2, p3), d);
}

inline double corner_radius_ratio(const double* p0, const double* p1, const double* p2,
                                  const double* p3) {
  double d;
  return radius_ratio_and_volume(p0, p1, p2, p3, d);
}

// The normals of the four faces, of length twice the face's area: face k omits
// corner k, ordered as topology.TET_FACES (outward for a positive tet).
inline void face_normals(const double* const p[4], double nrm[4][3]) {
  static constexpr int face[4][3] = {{1, 2, 3}, {0, 3, 2}, {0, 1, 3}, {0, 2, 1}};
  for (int k = 0; k < 4; ++k) {
    const double* a = p[face[k][0]];
    const double* b = p[face[k][1]];
    const double* c = p[face[k][2]];
    const double ux = b[0] - a[0], uy = b[1] - a[1], uz = b[2] - a[2];
    const double wx = c[0] - a[0], wy = c[1] - a[1], wz = c[2] - a[2];
    nrm[k][0] = uy * wz - uz * wy;
    nrm[k][1] = uz * wx - ux * wz;
    nrm[k][2] = ux * wy - uy * wx;
  }
}

// Whether vol6 (a volume, or six times it) is surely above scale * l2 ** 1.5
// (l2: the squared longest edge), for the checks' volume scan, whose floor must
// be numpy's l2 ** 1.5 (scans.cpp): l2 * sqrt(l2) is within a few ulp of
// pow(l2, 1.5), so a margin of 1e-12 decides for every tet but those within it
// of the floor (and for floors too small to keep their relative precision),
// which then take std::pow.  Only a sure answer: false means "compute it".
inline bool surely_above_floor(double vol6, double scale, double l2) {
  const double approx = scale * (l2 * std::sqrt(l2));
  return approx >= 1e-290 && vol6 > approx * (1.0 + 1e-12);
}

// Square of the longest edge.
inline double longest_edge2(const double* p0, const double* p1, const double* p2,
                            const double* p3) {
  const double* ends[6][2] = {{p0, p1}, {p0, p2}, {p0, p3}, {p1, p2}, {p1, p3}, {p2, p3}};
  double best = 0.0;
  for (auto& e : ends) {
    const double* a = e[0];
    const double* b = e[1];
    const double dx = a[0] - b[0], dy = a[1] - b[1], dz = a[2] - b[2];
    const double d = dx * dx + dy * dy + dz * dz;
    if (d > best) best = d;
  }
  return best;
}

// Twice the area of triangle abc, squared, and its square root.
inline double doubled_area2(const double* a, const double* b, const double* c) {
  const double ux = b[0] - a[0], uy = b[1] - a[1], uz = b[2] - a[2];
  const double wx = c[0] - a[0], wy = c[1] - a[1], wz = c[2] - a[2];
  const double cx = uy * wz - uz * wy, cy = uz * wx - ux * wz, cz = ux * wy - uy * wx;
  return cx * cx + cy * cy + cz * cz;
}
inline double doubled_area(const double* a, const double* b, const double* c) {
  return std::sqrt(doubled_area2(a, b, c));
}

inline double edge_length2(const double* a, const double* b) {
  const double dx = a[0] - b[0], dy = a[1] - b[1], dz = a[2] - b[2];
  return dx * dx + dy * dy + dz * dz;
}
inline double edge_length(const double* a, const double* b) {
  return std::sqrt(edge_length2(a, b));
}

// Smallest sine of the six dihedral angles over that of the regular tet:
// sin(theta_e) = 3 |V| l_e / (2 A_i A_j); signed, negative when inverted; 0
// when a face is flat (a select: a loop over tets calling this vectorises).
__attribute__((always_inline)) inline double corner_min_sine(const double* p0,
                                                             const double* p1,
                                                             const double* p2,
                                                             const double* p3) {
  const double vol6 = corner_volume6(p0, p1, p2, p3);
  const double a0 = doubled_area(p1, p2, p3);
  const double a1 = doubled_area(p0, p2, p3);
  const double a2 = doubled_area(p0, p1, p3);
  const double a3 = doubled_area(p0, p1, p2);
  const bool flat = (a0 <= 0.0) | (a1 <= 0.0) | (a2 <= 0.0) | (a3 <= 0.0);
  const double v = std::fabs(vol6);
  double best = v * edge_length(p2, p3) / (a0 * a1);
  best = std::min(best, v * edge_length(p1, p3) / (a0 * a2));
  best = std::min(best, v * edge_length(p1, p2) / (a0 * a3));
  best = std::min(best, v * edge_length(p0, p3) / (a1 * a2));
  best = std::min(best, v * edge_length(p0, p2) / (a1 * a3));
  best = std::min(best, v * edge_length(p0, p1) / (a2 * a3));
  best /= 2.0 * std::sqrt(2.0) / 3.0;
  return flat ? 0.0 : (vol6 > 0 ? best : -best);
}

// The squares' test of min_sine_at_least for a positive tet: vol6 = 6 V, a_k
// the squared doubled area of the face opposite corner k, e_ij the squared
// edge between corners i and j, t = g^2 K^2.  False when a face is flat.
// Bitwise & so that a loop over tets calling it has no branch (polish.cpp).
inline bool sine_squares_at_least(double vol6, double t, double a0, double a1,
                                  double a2, double a3, double e23, double e13,
                                  double e12, double e03, double e02, double e01) {
  const double v2 = vol6 * vol6;
  const bool flat = (a0 <= 0.0) | (a1 <= 0.0) | (a2 <= 0.0) | (a3 <= 0.0);
  return !flat & (v2 * e23 >= t * (a0 * a1)) & (v2 * e13 >= t * (a0 * a2)) &
         (v2 * e12 >= t * (a0 * a3)) & (v2 * e03 >= t * (a1 * a2)) &
         (v2 * e02 >= t * (a1 * a3)) & (v2 * e01 >= t * (a2 * a3));
}

// g^2 K^2 of that test (K = 2 sqrt 2 / 3, the regular tet's sine).
inline double sine_squares_limit(double g) { return g * g * (8.0 / 9.0); }

// Whether corner_min_sine(p0, p1, p2, p3) >= g, for the guards: for a positive
// tet and g > 0 by squares, with no square root or division (the polish tests
// every tet of a star at every accepted trial); the same answer but where the
// two sides agree to round-off.  sin / K >= g with sin = 6V l_e / (a_i a_j)
// (a: doubled face areas) is 36 V^2 l_e^2 >= g^2 K^2 a_i^2 a_j^2, K^2 = 8 / 9.
inline bool min_sine_at_least(const double* p0, const double* p1, const double* p2,
                              const double* p3, double g) {
  const double vol6 = corner_volume6(p0, p1, p2, p3);
  if (!(vol6 > 0.0) || !(g > 0.0)) return corner_min_sine(p0, p1, p2, p3) >= g;
  return sine_squares_at_least(
      vol6, sine_squares_limit(g), doubled_area2(p1, p2, p3), doubled_area2(p0, p2, p3),
      doubled_area2(p0, p1, p3), doubled_area2(p0, p1, p2), edge_length2(p2, p3),
      edge_length2(p1, p3), edge_length2(p1, p2), edge_length2(p0, p3),
      edge_length2(p0, p2), edge_length2(p0, p1));
}

// 12 (3 V)^(2/3) / sum l^2, signed: negative when inverted.
inline double corner_mean_ratio(const double* p0, const double* p1, const double* p2,
                                const double* p3) {
  const double vol = corner_volume6(p0, p1, p2, p3) / 6.0;
  const double* ends[6][2] = {{p0, p1}, {p0, p2}, {p0, p3}, {p1, p2}, {p1, p3}, {p2, p3}};
  double l2 = 0.0;
  for (auto& e : ends) {
    const double* a = e[0];
    const double* b = e[1];
    l2 += (a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) +
          (a[2] - b[2]) * (a[2] - b[2]);
  }
  if (l2 <= 0.0) return 0.0;
  const double c = std::cbrt(3.0 * std::fabs(vol));
  const double q = 12.0 * (c * c) / l2;  // numba: 12.0 * cbrt(.) ** 2 / l2
  return vol > 0 ? q : -q;
}

__attribute__((always_inline)) inline double signed_rho(const double* p0, const double* p1, const double* p2,
                         const double* p3) {
  double d;
  const double q = radius_ratio_and_volume(p0, p1, p2, p3, d);
  return d > 0 ? q : -q;
}

// Quality by metric id, negative when inverted.
inline double corner_quality(int metric, const double* p0, const double* p1,
                             const double* p2, const double* p3) {
  if (metric == DIHEDRAL) return corner_min_sine(p0, p1, p2, p3);
  if (metric == MEAN_RATIO) return corner_mean_ratio(p0, p1, p2, p3);
  if (metric == COMBINED)
    return std::min(corner_min_sine(p0, p1, p2, p3), signed_rho(p0, p1, p2, p3));
  return signed_rho(p0, p1, p2, p3);
}

// corner_quality for a metric fixed at compile time, for the lane loops
// (lanes.hpp): the radius ratio, the min sine or the worse of the two (the
// mean ratio's cbrt is a library call, which such a loop cannot take).
template <int Metric>
__attribute__((always_inline)) inline double lane_quality(const double* p0,
                                                          const double* p1,
                                                          const double* p2,
                                                          const double* p3) {
  static_assert(Metric != MEAN_RATIO, "the mean ratio takes a plain loop");
  if constexpr (Metric == RADIUS_RATIO) {
    return signed_rho(p0, p1, p2, p3);
  } else if constexpr (Metric == DIHEDRAL) {
    return corner_min_sine(p0, p1, p2, p3);
  } else {
    return std::min(corner_min_sine(p0, p1, p2, p3), signed_rho(p0, p1, p2, p3));
  }
}

// Radius ratio of (x, pa, pb, pc) and, into grad, its gradient in x.
// With a, b, c the edges from x, D = a . (b x c) and the far face's doubled
// normal G = (b - a) x (c - a): dD/dx = -G; the circumcentre offset is
// u = N / (2 D) and implicit differentiation of the circumcentre equations gives
// dR/dx = u (2 w . u - 1) / R with w = G / (2 D); a face (x, p, q) of doubled
// normal m has dA/dx = (p - q) x m / (2 |m|).  Then rho = 3 D / (2 S R) and
// grad rho = rho (D'/D - S'/S - R'/R).  Returns -1 (and a zero gradient) when
// the tet is flat or inverted (kernels.rho_and_gradient).
// always inlined: the polish's loop over a star vectorises only then
__attribute__((always_inline)) inline double rho_and_gradient(const double* x, const double* pa, const double* pb,
                               const double* pc, double* grad) {
  const double ax = pa[0] - x[0], ay = pa[1] - x[1], az = pa[2] - x[2];
  const double bx = pb[0] - x[0], by = pb[1] - x[1], bz = pb[2] - x[2];
  const double cx = pc[0] - x[0], cy = pc[1] - x[1], cz = pc[2] - x[2];
  const double bcx = by * cz - bz * cy, bcy = bz * cx - bx * cz, bcz = bx * cy - by * cx;
  const double cax = cy * az - cz * ay, cay = cz * ax - cx * az, caz = cx * ay - cy * ax;
  const double abx = ay * bz - az * by, aby = az * bx - ax * bz, abz = ax * by - ay * bx;
  const double d = ax * bcx + ay * bcy + az * bcz;
  const double gx = bcx + cax + abx, gy = bcy + cay + aby, gz = bcz + caz + abz;
  const double la = ax * ax + ay * ay + az * az;
  const double lb = bx * bx + by * by + bz * bz;
  const double lc = cx * cx + cy * cy + cz * cz;
  const double ux = (la * bcx + lb * cax + lc * abx) / (2.0 * d);
  const double uy = (la * bcy + lb * cay + lc * aby) / (2.0 * d);
  const double uz = (la * bcz + lb * caz + lc * abz) / (2.0 * d);
  const double r = std::sqrt(ux * ux + uy * uy + uz * uz);
  const double nab = std::sqrt(abx * abx + aby * aby + abz * abz);
  const double nbc = std::sqrt(bcx * bcx + bcy * bcy + bcz * bcz);
  const double nca = std::sqrt(cax * cax + cay * cay + caz * caz);
  const double ng = std::sqrt(gx * gx + gy * gy + gz * gz);
  const double s = 0.5 * (nab + nbc + nca + ng);
  const double rho = std::min(3.0 * d / (2.0 * s * r), 1.0);
  const double wu = (gx * ux + gy * uy + gz * uz) / (2.0 * d);
  const double fr = (2.0 * wu - 1.0) / (r * r);  // dR/dx / R = u * fr
  // dS/dx: faces (x, pa, pb), (x, pb, pc), (x, pc, pa) with normals ab, bc, ca
  double sx = ((ay - by) * abz - (az - bz) * aby) / nab;
  double sy = ((az - bz) * abx - (ax - bx) * abz) / nab;
  double sz = ((ax - bx) * aby - (ay - by) * abx) / nab;
  sx += ((by - cy) * bcz - (bz - cz) * bcy) / nbc;
  sy += ((bz - cz) * bcx - (bx - cx) * bcz) / nbc;
  sz += ((bx - cx) * bcy - (by - cy) * bcx) / nbc;
  sx += ((cy - ay) * caz - (cz - az) * cay) / nca;
  sy += ((cz - az) * cax - (cx - ax) * caz) / nca;
  sz += ((cx - ax) * cay - (cy - ay) * cax) / nca;
  const double inv_s = 0.5 / s;  // dA = (p - q) x m / (2 |m|)
  // selects, not early returns, so that a loop over a star's tets vectorises
  // (-fno-trapping-math lets the discarded lanes divide by zero); a flat or
  // inverted tet (d <= 0, then nothing else is looked at) gives -1 and a zero
  // gradient, as do the degenerate ones
  const bool bad = !(d > 0.0) ||
                   (r <= 0.0 || s <= 0.0 || nab <= 0.0 || nbc <= 0.0 || nca <= 0.0);
  grad[0] = bad ? 0.0 : rho * (-gx / d - sx * inv_s - ux * fr);
  grad[1] = bad ? 0.0 : rho * (-gy / d - sy * inv_s - uy * fr);
  grad[2] = bad ? 0.0 : rho * (-gz / d - sz * inv_s - uz * fr);
  return bad ? -1.0 : rho;
}

// The corners of tet t other than local k, ordered so that (corner k, a, b, c)
// is an even permutation (same orientation).
inline void others_of(Tets tets, index_t t, int k, index_t& a, index_t& b, index_t& c) {
  const index_t* q = tets[t];
  switch (k) {
    case 0: a = q[1]; b = q[2]; c = q[3]; break;
    case 1: a = q[0]; b = q[3]; c = q[2]; break;
    case 2: a = q[0]; b = q[1]; c = q[3]; break;
    default: a = q[0]; b = q[2]; c = q[1]; break;
  }
}

}  // namespace odt

// Scaled geometric predicates and the per-tet quality of the flip kernels
// (odt_cli/engine/retriangulate.py), inline so the flip loops evaluate them
// without a call.  Same operations in the same order as the numba code they
// replace, so every value agrees bit for bit (no -ffast-math, no FMA
// contraction: see CMakeLists.txt).
//
// The metric ids here are retriangulate.METRICS ("radius_ratio", "mean_ratio",
// "min_sine", "min_sine_rho"), not the ids of tet.hpp: the flips score tets by
// their own formulas (the radius ratio unclamped, the mean ratio with
// cbrt(.)^2), as they always have.
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>

#include "arrays.hpp"

namespace odt {
namespace flip {

// A new tet is accepted only if 6 V > VOLUME_EPS * (its longest edge)^3.
constexpr double VOLUME_EPS = 1e-12;
// e is strictly inside the circumsphere only above INSPHERE_EPS * L^5.
constexpr double INSPHERE_EPS = 1e-10;
// d, e and an edge are coplanar (4-4 flip) when 6 V / l^3 > -COPLANAR_EPS.
constexpr double COPLANAR_EPS = 1e-8;
// Largest ring of tets around an edge that edge removal considers.
constexpr int MAX_RING = 7;
constexpr int MAX_NEW = 2 * (MAX_RING - 2);  // tets made by the largest removal
// Largest number of sandwiched triangles multi-face removal considers.
constexpr int MAX_SANDWICH = MAX_RING - 2;
// Fresh slots one visit of a tet can use in the quality driver.
constexpr int SLOTS_PER_VISIT = 4 * 1 + 6 * (MAX_NEW - MAX_RING);
// Every metric is at most 1; bounds what a partial triangulation can gain.
constexpr double QMAX = 1.0 + 1e-6;
constexpr int N_KINDS = 10;  // retriangulate.FLIP_KINDS
constexpr double NO_QUALITY = -std::numeric_limits<double>::infinity();
// retriangulate.SINE_RHO_WEIGHT = sin(30 deg) / (2 sqrt(2) / 3) / 0.45, as
// numpy computes it (the tests check that the two agree).
constexpr double SINE_RHO_WEIGHT = 0x1.2db2eaabf5c7ep+0;

enum FlipMetric : int { RADIUS_RATIO = 0, MEAN_RATIO = 1, MIN_SINE = 2, SINE_RHO = 3 };

// det(b - a, c - a, d - a) / l_max^3, 0 for a collapsed tet.
inline double orient_scaled(Points points, index_t a, index_t b, index_t c,
                            index_t d) {
  const double* pa = points[a];
  const double* pb = points[b];
  const double* pc = points[c];
  const double* pd = points[d];
  const double ax = pb[0] - pa[0], ay = pb[1] - pa[1], az = pb[2] - pa[2];
  const double bx = pc[0] - pa[0], by = pc[1] - pa[1], bz = pc[2] - pa[2];
  const double cx = pd[0] - pa[0], cy = pd[1] - pa[1], cz = pd[2] - pa[2];
  const double det =
      ax * (by * cz - bz * cy) - ay * (bx * cz - bz * cx) + az * (bx * cy - by * cx);
  double l2 = std::max(ax * ax + ay * ay + az * az, bx * bx + by * by + bz * bz);
  l2 = std::max(l2, cx * cx + cy * cy + cz * cz);
  double dx = bx - ax, dy = by - ay, dz = bz - az;
  l2 = std::max(l2, dx * dx + dy * dy + dz * dz);
  dx = cx - ax, dy = cy - ay, dz = cz - az;
  l2 = std::max(l2, dx * dx + dy * dy + dz * dz);
  dx = cx - bx, dy = cy - by, dz = cz - bz;
  l2 = std::max(l2, dx * dx + dy * dy + dz * dz);
  if (l2 == 0.0) return 0.0;
  return det / (l2 * std::sqrt(l2));
}

// The lifted 4x4 determinant (rows p - e, |p - e|^2) of Shewchuk's insphere,
// negated (> 0 when e is inside the circumsphere of positive abcd), and L^2 (L
// the largest distance from e to a, b, c, d).
struct Lifted {
  double det;  // -Shewchuk's insphere
  double l2;
};
inline Lifted insphere_lifted(Points points, index_t a, index_t b, index_t c,
                              index_t d, index_t e) {
  const double* pa = points[a];
  const double* pb = points[b];
  const double* pc = points[c];
  const double* pd = points[d];
  const double* pe = points[e];
  const double aex = pa[0] - pe[0], aey = pa[1] - pe[1], aez = pa[2] - pe[2];
  const double bex = pb[0] - pe[0], bey = pb[1] - pe[1], bez = pb[2] - pe[2];
  const double cex = pc[0] - pe[0], cey = pc[1] - pe[1], cez = pc[2] - pe[2];
  const double dex = pd[0] - pe[0], dey = pd[1] - pe[1], dez = pd[2] - pe[2];
  const double ab = aex * bey - bex * aey;
  const double bc = bex * cey - cex * bey;
  const double cd = cex * dey - dex * cey;
  const double da = dex * aey - aex * dey;
  const double ac = aex * cey - cex * aey;
  const double bd = bex * dey - dex * bey;
  const double abc = aez * bc - bez * ac + cez * ab;
  const double bcd = bez * cd - cez * bd + dez * bc;
  const double cda = cez * da + dez * ac + aez * cd;
  const double dab = dez * ab + aez * bd + bez * da;
  const double alift = aex * aex + aey * aey + aez * aez;
  const double blift = bex * bex + bey * bey + bez * bez;
  const double clift = cex * cex + cey * cey + cez * cez;
  const double dlift = dex * dex + dey * dey + dez * dez;
  const double det = (dlift * abc - clift * dab) + (blift * cda - alift * bcd);
  const double l2 = std::max(std::max(alift, blift), std::max(clift, dlift));
  // Shewchuk's insphere is positive inside for the opposite orientation
  return {-det, l2};
}

// > 0 when e is inside the circumsphere of positive abcd: insphere_lifted's
// determinant over L^5, 0 when L = 0.
inline double insphere_scaled(Points points, index_t a, index_t b, index_t c,
                              index_t d, index_t e) {
  const Lifted s = insphere_lifted(points, a, b, c, d, e);
  if (s.l2 == 0.0) return 0.0;
  return s.det / (s.l2 * s.l2 * std::sqrt(s.l2));
}

// insphere_scaled(...) > INSPHERE_EPS, without the root and the division where
// the determinant's sign decides: a quotient by a positive L^5 has the sign of
// the determinant, so with INSPHERE_EPS >= 0 a determinant that is not > 0
// (NaN included) can never pass; the others are compared as before.
static_assert(INSPHERE_EPS >= 0.0, "the shortcut needs a non-negative tolerance");
inline bool inside_sphere(Points points, index_t a, index_t b, index_t c, index_t d,
                          index_t e) {
  const Lifted s = insphere_lifted(points, a, b, c, d, e);
  if (!(s.det > 0.0) || s.l2 == 0.0) return false;
  return s.det / (s.l2 * s.l2 * std::sqrt(s.l2)) > INSPHERE_EPS;
}

// Signed quality of (p0, p1, p2, p3) by FlipMetric: with a, b, c the edges from
// p0, D = a . (b x c), N = |a|^2 (b x c) + |b|^2 (c x a) + |c|^2 (a x b) and S
// the total face area: radius ratio 3 D |D| / (S |N|); mean ratio
// 12 (3 V)^(2/3) / sum(l^2); min sine min_e 3 V l_e / (2 A_f A_g) over
// 2 sqrt(2) / 3.  With `check`, -inf unless orient_scaled > VOLUME_EPS (the
// same operations as orient_scaled, so the same verdict bit for bit).
inline double quality_of(int metric, bool check, const double* p0, const double* p1,
                         const double* p2, const double* p3) {
  const double ax = p1[0] - p0[0], ay = p1[1] - p0[1], az = p1[2] - p0[2];
  const double bx = p2[0] - p0[0], by = p2[1] - p0[1], bz = p2[2] - p0[2];
  const double cx = p3[0] - p0[0], cy = p3[1] - p0[1], cz = p3[2] - p0[2];
  // cross products
  const double bcx = by * cz - bz * cy, bcy = bz * cx - bx * cz;
  const double bcz = bx * cy - by * cx;
  const double cax = cy * az - cz * ay, cay = cz * ax - cx * az;
  const double caz = cx * ay - cy * ax;
  const double abx = ay * bz - az * by, aby = az * bx - ax * bz;
  const double abz = ax * by - ay * bx;
  const double det = ax * bcx + ay * bcy + az * bcz;
  const double la = ax * ax + ay * ay + az * az;
  const double lb = bx * bx + by * by + bz * bz;
  const double lc = cx * cx + cy * cy + cz * cz;
  const double ux = bx - ax, uy = by - ay, uz = bz - az;
  const double vx = cx - ax, vy = cy - ay, vz = cz - az;
  const double wx = cx - bx, wy = cy - by, wz = cz - bz;
  const double lu = ux * ux + uy * uy + uz * uz;
  const double lv = vx * vx + vy * vy + vz * vz;
  const double lw = wx * wx + wy * wy + wz * wz;
  if (check) {
    double l2 = std::max(la, lb);
    l2 = std::max(l2, lc);
    l2 = std::max(l2, lu);
    l2 = std::max(l2, lv);
    l2 = std::max(l2, lw);
    if (l2 == 0.0 || !(det / (l2 * std::sqrt(l2)) > VOLUME_EPS)) return NO_QUALITY;
  }
  // the face opposite corner 0 has normal (b - a) x (c - a) = bc + ca + ab
  const double f0x = bcx + cax + abx, f0y = bcy + cay + aby, f0z = bcz + caz + abz;
  const double area0 = 0.5 * std::sqrt(f0x * f0x + f0y * f0y + f0z * f0z);
  const double area1 = 0.5 * std::sqrt(bcx * bcx + bcy * bcy + bcz * bcz);
  const double area2 = 0.5 * std::sqrt(cax * cax + cay * cay + caz * caz);
  const double area3 = 0.5 * std::sqrt(abx * abx + aby * aby + abz * abz);
  double rho = 0.0;
  if (metric == RADIUS_RATIO || metric == SINE_RHO) {
    const double nx = la * bcx + lb * cax + lc * abx;
    const double ny = la * bcy + lb * cay + lc * aby;
    const double nz = la * bcz + lb * caz + lc * abz;
    const double denom =
        (area0 + area1 + area2 + area3) * std::sqrt(nx * nx + ny * ny + nz * nz);
    if (denom <= 0.0) return 0.0;
    rho = 3.0 * det * std::fabs(det) / denom;
    if (metric == RADIUS_RATIO) return rho;
  }
  const double vol = det / 6.0;
  if (metric == MEAN_RATIO) {
    const double l2 = la + lb + lc + lu + lv + lw;
    if (l2 <= 0.0) return 0.0;
    const double c = std::cbrt(3.0 * std::fabs(vol));
    const double q = 12.0 * (c * c) / l2;
    return vol >= 0.0 ? q : -q;
  }
  // min sine: edge (i, j) lies on the two faces omitting the other two corners
  const double l2s[6] = {la, lb, lc, lu, lv, lw};
  const double aas[6] = {area2 * area3, area1 * area3, area1 * area2,
                         area0 * area3, area0 * area2, area0 * area1};
  double best = std::numeric_limits<double>::infinity();
  for (int k = 0; k < 6; ++k) {
    if (aas[k] <= 0.0) return 0.0;
    const double s = 1.5 * std::fabs(vol) * std::sqrt(l2s[k]) / aas[k];
    if (s < best) best = s;
  }
  best = best / (2.0 * std::sqrt(2.0) / 3.0);
  best = vol >= 0.0 ? best : -best;
  if (metric == SINE_RHO) return std::min(best, SINE_RHO_WEIGHT * rho);
  return best;
}

// retriangulate._quality: the signed quality of tet (i0, i1, i2, i3).
inline double quality(Points points, int metric, index_t i0, index_t i1, index_t i2,
                      index_t i3) {
  return quality_of(metric, false, points[i0], points[i1], points[i2], points[i3]);
}

// retriangulate._tet_quality: quality if orient_scaled > VOLUME_EPS, else -inf.
inline double tet_quality(Points points, int metric, index_t a, index_t b, index_t c,
                          index_t d) {
  return quality_of(metric, true, points[a], points[b], points[c], points[d]);
}

// The same three of a tet given as a row of four point indices (index_t, or
// the 32-bit slot_t of the flip slots).
template <typename I>
inline double orient_row(Points points, const I* r) {
  return orient_scaled(points, r[0], r[1], r[2], r[3]);
}
template <typename I>
inline double quality_row(Points points, int metric, const I* r) {
  return quality(points, metric, r[0], r[1], r[2], r[3]);
}
template <typename I>
inline double tet_quality_row(Points points, int metric, const I* r) {
  return tet_quality(points, metric, r[0], r[1], r[2], r[3]);
}

}  // namespace flip
}  // namespace odt

// TEMPORARY copy of kernels.rho_and_gradient for optimize.cpp and polish.cpp,
// until the cpp-measures helper lands it in tet.hpp (then this file goes and the
// callers drop the ``tmp::`` qualifier).  Its own namespace so that both copies
// can coexist for a while without a redefinition.
#pragma once

#include <algorithm>
#include <cmath>

namespace odt {
namespace tmp {

// Radius ratio of (x, pa, pb, pc) and, into grad, its gradient in x.
//
// With a, b, c the edges from x, D = a . (b x c) and the far face's doubled
// normal G = (b - a) x (c - a): dD/dx = -G; the circumcentre offset is
// u = N / (2 D) and implicit differentiation of the circumcentre equations
// gives dR/dx = u (2 w . u - 1) / R with w = G / (2 D); a face (x, p, q) of
// doubled normal m has dA/dx = (p - q) x m / (2 |m|).  Then rho = 3 D / (2 S R)
// and grad rho = rho (D'/D - S'/S - R'/R).  Returns -1 (and a zero gradient)
// when the tet is flat or inverted.  Same operations in the same order as the
// numba helper.
inline double rho_and_gradient(const double* x, const double* pa, const double* pb,
                               const double* pc, double* grad) {
  const double ax = pa[0] - x[0], ay = pa[1] - x[1], az = pa[2] - x[2];
  const double bx = pb[0] - x[0], by = pb[1] - x[1], bz = pb[2] - x[2];
  const double cx = pc[0] - x[0], cy = pc[1] - x[1], cz = pc[2] - x[2];
  const double bcx = by * cz - bz * cy, bcy = bz * cx - bx * cz, bcz = bx * cy - by * cx;
  const double cax = cy * az - cz * ay, cay = cz * ax - cx * az, caz = cx * ay - cy * ax;
  const double abx = ay * bz - az * by, aby = az * bx - ax * bz, abz = ax * by - ay * bx;
  const double d = ax * bcx + ay * bcy + az * bcz;
  grad[0] = grad[1] = grad[2] = 0.0;
  if (!(d > 0.0)) return -1.0;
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
  if (r <= 0.0 || s <= 0.0 || nab <= 0.0 || nbc <= 0.0 || nca <= 0.0) return -1.0;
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
  grad[0] = rho * (-gx / d - sx * inv_s - ux * fr);
  grad[1] = rho * (-gy / d - sy * inv_s - uy * fr);
  grad[2] = rho * (-gz / d - sz * inv_s - uz * fr);
  return rho;
}

}  // namespace tmp
}  // namespace odt

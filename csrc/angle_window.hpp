// The dihedral-angle window: by default no move or flip may take the mesh's
// smallest dihedral angle below the input's, nor its largest above the
// input's (issue 15, "nothing made worse"; ImproveOptions.keep_angles).
//
// A tet's excess is how far its six dihedral angles leave [lo, hi], on a
// monotone scale of the angle difference d (angle_order: sin d where
// |d| <= pi / 2, continued to +-2 at +-pi), so that only sines and cosines of
// the angles are needed: each angle's from its faces' normals n_i, n_j as
// sin = |n_i x n_j| / (|n_i| |n_j|), cos = -n_i . n_j / (|n_i| |n_j|), the
// quantities whose atan2 the report takes (measures.cpp, tet_measures).
//
// A move or flip replacing tets O by tets N is allowed when
//   max_N excess <= max(max_O excess, 0) - WINDOW_MARGIN:
// new tets lie strictly inside the window where the old ones did not leave
// it, and are strictly less far outside where one already was.  The margin
// (1e-12 on the sine scale, an angle of 1e-12 rad) is far above the rounding of
// either computation, so the report's atan2 figures of the new tets are
// inside [lo, hi] exactly; tets nothing touched keep their figures bit for bit.
#pragma once

#include <algorithm>
#include <cmath>

#include "arrays.hpp"
#include "tet.hpp"

namespace odt {

constexpr double WINDOW_MARGIN = 1e-12;
// The excess of a flat tet (a face of zero area): above every real excess.
constexpr double WINDOW_FLAT = 4.0;

struct AngleWindow {
  bool on = false;
  double sin_lo = 0.0, cos_lo = 1.0;   // the smallest angle allowed
  double sin_hi = 0.0, cos_hi = -1.0;  // the largest
};

// The window [lo, hi] (radians); NaN in either bound switches it off, as does
// the whole range [0, pi].
inline AngleWindow angle_window(double lo, double hi) {
  AngleWindow w;
  if (!(lo == lo && hi == hi) || (lo <= 0.0 && hi >= M_PI)) return w;
  w.on = true;
  w.sin_lo = std::sin(lo);
  w.cos_lo = std::cos(lo);
  w.sin_hi = std::sin(hi);
  w.cos_hi = std::cos(hi);
  return w;
}

// Monotone in the angle d in [-pi, pi] given by its sine and cosine: sin d on
// [-pi/2, pi/2], 2 - sin d beyond pi/2, -2 - sin d below -pi/2.
inline double angle_order(double s, double c) {
  if (c >= 0.0) return s;
  return s >= 0.0 ? 2.0 - s : -2.0 - s;
}

// The excess of tet (p0, p1, p2, p3); at most 0 when every dihedral angle lies
// in the window, WINDOW_FLAT when a face has no area.
inline double window_excess(const AngleWindow& w, const double* p0, const double* p1,
                            const double* p2, const double* p3) {
  const double* p[4] = {p0, p1, p2, p3};
  double nrm[4][3];
  face_normals(p, nrm);  // their orientation does not matter to the angles
  double inv[4];
  for (int k = 0; k < 4; ++k) {
    const double len = std::sqrt(nrm[k][0] * nrm[k][0] + nrm[k][1] * nrm[k][1] +
                                 nrm[k][2] * nrm[k][2]);
    if (!(len > 0.0)) return WINDOW_FLAT;
    inv[k] = 1.0 / len;
  }
  double excess = -WINDOW_FLAT;
  for (int i = 0; i < 4; ++i) {
    for (int j = i + 1; j < 4; ++j) {
      const double* a = nrm[i];
      const double* b = nrm[j];
      const double cx = a[1] * b[2] - a[2] * b[1];
      const double cy = a[2] * b[0] - a[0] * b[2];
      const double cz = a[0] * b[1] - a[1] * b[0];
      const double scale = inv[i] * inv[j];
      const double s = std::sqrt(cx * cx + cy * cy + cz * cz) * scale;
      const double c = -(a[0] * b[0] + a[1] * b[1] + a[2] * b[2]) * scale;
      // d = lo - theta (positive: below the window)
      const double below =
          angle_order(w.sin_lo * c - w.cos_lo * s, w.cos_lo * c + w.sin_lo * s);
      // d = theta - hi (positive: above it)
      const double above =
          angle_order(s * w.cos_hi - c * w.sin_hi, c * w.cos_hi + s * w.sin_hi);
      excess = std::max(excess, std::max(below, above));
    }
  }
  return excess;
}

inline double window_excess_row(Points points, const AngleWindow& w, const index_t* r) {
  return window_excess(w, points[r[0]], points[r[1]], points[r[2]], points[r[3]]);
}

// The worst excess of the tets (x, a, b, c) over the n triangles of a vertex's
// link, corners(j, a, b, c) giving triangle j; it stops early once one exceeds
// `stop` (a caller testing against a limit needs no more).
template <typename Corners>
inline double link_excess(const AngleWindow& w, Points points, const double* x,
                          index_t n, Corners&& corners, double stop = WINDOW_FLAT) {
  double worst = -WINDOW_FLAT;
  for (index_t j = 0; j < n && worst <= stop; ++j) {
    index_t a, b, c;
    corners(j, a, b, c);
    worst = std::max(worst, window_excess(w, x, points[a], points[b], points[c]));
  }
  return worst;
}

// The most the new tets may exceed the window, given the old tets' worst excess.
inline double window_limit(double old_excess) {
  return std::max(old_excess, 0.0) - WINDOW_MARGIN;
}

}  // namespace odt

// Star helpers shared by the worst-vertex optimisation (optimize.cpp) and the
// mean polish (polish.cpp): the slide constraints of --boundary slide, a star's
// length scale, and its quality with one vertex moved.  Same operations in the
// same order as the numba helpers of odt_cli/engine/optimize.py (the reference
// engine), so the results agree bit for bit.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <vector>

#include "angle_window.hpp"
#include "arrays.hpp"
#include "tet.hpp"

namespace odt {

constexpr double kInf = std::numeric_limits<double>::infinity();

// The stars of every vertex as a CSR pair (topology.vertex_tets): the tets
// around v are indices[indptr[v] .. indptr[v + 1]).
struct Stars {
  Vec<const index_t> indptr;
  Vec<const index_t> indices;
};

// How each vertex may move (optimize.SlideConstraints): mode 0 freely, 1 in the
// plane of unit normal direction[v], 2 along the line direction[v], 3 in the
// tangent plane of normal direction[v] and never farther than cap[v] from
// anchor[v] (cap is +inf for the others).
struct Slide {
  Vec<const std::int8_t> mode;
  Points direction;
  Points anchor;
  Vec<const double> cap;
};

// Whether x lies within cap[v] of anchor[v].
inline bool within_cap(const Slide& slide, index_t v, const double* x) {
  const double cap = slide.cap[v];
  if (cap == kInf) return true;
  const double* a = slide.anchor[v];
  const double d =
      (x[0] - a[0]) * (x[0] - a[0]) + (x[1] - a[1]) * (x[1] - a[1]) +
      (x[2] - a[2]) * (x[2] - a[2]);
  return d <= cap * cap;
}

// Project a step on what a vertex may do: mode 0 any, 1 and 3 the plane of
// normal d, 2 the line d.
inline void project(int mode, const double* d, double& x, double& y, double& z) {
  if (mode == 1 || mode == 3) {
    const double s = x * d[0] + y * d[1] + z * d[2];
    x = x - s * d[0];
    y = y - s * d[1];
    z = z - s * d[2];
  } else if (mode == 2) {
    const double s = x * d[0] + y * d[1] + z * d[2];
    x = s * d[0];
    y = s * d[1];
    z = s * d[2];
  }
}

// Length scale of a star: the mean distance from v to the other corners (each
// counted once per tet it shares with v).
inline double star_scale(Points points, Tets tets, Vec<const index_t> indices,
                         index_t start, index_t stop, index_t v) {
  double total = 0.0;
  index_t count = 0;
  const double* pv = points[v];
  for (index_t j = start; j < stop; ++j) {
    const index_t* q = tets[indices[j]];
    for (int k = 0; k < 4; ++k) {
      const index_t w = q[k];
      if (w == v) continue;
      const double* pw = points[w];
      total += std::sqrt((pw[0] - pv[0]) * (pw[0] - pv[0]) +
                         (pw[1] - pv[1]) * (pw[1] - pv[1]) +
                         (pw[2] - pv[2]) * (pw[2] - pv[2]));
      ++count;
    }
  }
  return total / static_cast<double>(count);
}

// Quality of tet t with its corner v at x (corners in the tet's own order).
inline double tet_quality_at(Points points, Tets tets, index_t t, index_t v,
                             const double* x, int metric) {
  const index_t* q = tets[t];
  const double* p0 = q[0] == v ? x : points[q[0]];
  const double* p1 = q[1] == v ? x : points[q[1]];
  const double* p2 = q[2] == v ? x : points[q[2]];
  const double* p3 = q[3] == v ? x : points[q[3]];
  return corner_quality(metric, p0, p1, p2, p3);
}

// Minimum quality over the star with v at x; each tet's value into qual.
inline double star_min(Points points, Tets tets, Vec<const index_t> indices,
                       index_t start, index_t stop, index_t v, const double* x,
                       int metric, double* qual) {
  double worst = kInf;
  for (index_t j = start; j < stop; ++j) {
    const double q = tet_quality_at(points, tets, indices[j], v, x, metric);
    qual[j - start] = q;
    if (q < worst) worst = q;
  }
  return worst;
}

struct StarSum {
  double total, worst, worst_guard;
};

// Total and minimum of metric over the star with v at x, and minimum of guard
// (only with with_guard; +inf otherwise).
inline StarSum star_sum(Points points, Tets tets, Vec<const index_t> indices,
                        index_t start, index_t stop, index_t v, const double* x,
                        int metric, int guard, bool with_guard) {
  StarSum out{0.0, kInf, kInf};
  for (index_t j = start; j < stop; ++j) {
    const index_t t = indices[j];
    const double q = tet_quality_at(points, tets, t, v, x, metric);
    out.total += q;
    if (q < out.worst) out.worst = q;
    if (with_guard) {
      const double qg = tet_quality_at(points, tets, t, v, x, guard);
      if (qg < out.worst_guard) out.worst_guard = qg;
    }
  }
  return out;
}

// The star's worst dihedral-window excess (angle_window.hpp) with v at x.
inline double star_window(Points points, Tets tets, Vec<const index_t> indices,
                          index_t start, index_t stop, index_t v, const double* x,
                          const AngleWindow& window) {
  double worst = -WINDOW_FLAT;
  for (index_t j = start; j < stop; ++j) {
    const index_t* q = tets[indices[j]];
    const double* p0 = q[0] == v ? x : points[q[0]];
    const double* p1 = q[1] == v ? x : points[q[1]];
    const double* p2 = q[2] == v ? x : points[q[2]];
    const double* p3 = q[3] == v ? x : points[q[3]];
    worst = std::max(worst, window_excess(window, p0, p1, p2, p3));
  }
  return worst;
}

// Whether moving v to x keeps the window, given window_limit of the star's
// excess before the move (a window that is off always holds).
inline bool keeps_window(Points points, Tets tets, Vec<const index_t> indices,
                         index_t start, index_t stop, index_t v, const double* x,
                         const AngleWindow& window, double limit) {
  return !window.on ||
         star_window(points, tets, indices, start, stop, v, x, window) <= limit;
}

// Most tets around any of vertices, at least 1: the per-vertex scratch size.
inline index_t largest_star(Vec<const index_t> indptr, Vec<const index_t> vertices) {
  index_t out = 1;
  for (index_t i = 0; i < vertices.n; ++i) {
    const index_t v = vertices[i];
    out = std::max(out, indptr[v + 1] - indptr[v]);
  }
  return out;
}

// Scratch of at least n elements owned by the calling thread, reused from vertex
// to vertex and call to call (it only grows), so no vertex allocates.
template <typename T>
T* thread_scratch(std::size_t n) {
  thread_local std::vector<T> buf;
  if (buf.size() < n) buf.resize(n);
  return buf.data();
}

// Colour classes as a CSR pair (topology.color_class_arrays): class c is
// class_idx[class_ptr[c] .. class_ptr[c + 1]); no two of its vertices share a tet.
struct Classes {
  Vec<const index_t> class_ptr;
  Vec<const index_t> class_idx;
};

// Vertices per thread below which a colour class runs on one thread: a vertex
// costs tens of star evaluations, so a thread pays off from a few dozen.
constexpr index_t kVerticesPerThread = 32;

}  // namespace odt

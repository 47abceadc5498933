// Per-tet measures and whole-mesh scans (the numba module kernels.py).
#pragma once

#include <cstdint>

#include "arrays.hpp"

namespace odt {

// Columns of tet_measures (kernels.MEASURE_COLUMNS).
constexpr int MEASURE_COLUMNS = 6;

// Smallest q over each vertex's tets with mask set (+inf elsewhere); out has n.
void vertex_min(Tets tets, Vec<const double> q, Vec<const bool> mask, Vec<double> out);

// Signed quality of every tet by metric id (tet.hpp's Metric); out has tets.n.
void tet_qualities(Points points, Tets tets, int metric, Vec<double> out, int threads);

// tet_qualities after a flip call, from old (one per input tet): the kept tets
// (kept[t]: an input tet no flip rewrote) are the survived input tets
// (survived[i]) in the same order and take their old values, the others are
// measured; false, with out unfinished, if the two counts differ.
bool carried_qualities(Points points, Tets tets, int metric, Vec<const double> old,
                       Vec<const bool> kept, Vec<const bool> survived,
                       Vec<double> out, int threads);

// Clearly inverted tets (6 V < -floor) and flat or inverted ones (6 V <= floor),
// floor = 6e-12 * longest edge^3 as in invariants.volume_floor.
void inverted_and_flat(Points points, Tets tets, std::int64_t& inverted,
                       std::int64_t& flat, int threads);

// Every figure `odt stats` needs of each tet, row-major (tets.n, 6): six times
// the signed volume, radius ratio, smallest and largest dihedral angle
// (radians), mean ratio, share of the ODT energy.
void tet_measures(Points points, Tets tets, double* out, int threads);

// The largest radius ratio any apex gives over the triangle (pa, pb, pc), by
// gradient ascent: a lower bound of the true maximum.
double best_apex_radius_ratio(const double* pa, const double* pb, const double* pc);

// best_apex_radius_ratio of every triangle of faces; out has faces.n.
void face_rho_bounds(Points points, Faces faces, Vec<double> out, int threads);

}  // namespace odt

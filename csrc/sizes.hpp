// Per-vertex element sizes for the density-weighted ODT (odt_cli/engine/sizing.py).
#pragma once

#include "arrays.hpp"

namespace odt {

// Edge of the regular tet whose volume is the mean of each vertex's tets
// (sizing.star_sizes); NaN for a vertex in no tet.
void star_sizes(Points points, Tets tets, Vec<double> out);

// `rounds` of averaging log h over the vertices of each vertex's tets
// (sizing.smooth_over_tets); a vertex in no tet keeps its size.
void smooth_over_tets(Vec<const double> sizes, Tets tets, int rounds, Vec<double> out);

}  // namespace odt

// Per-tet measures and whole-mesh scans (the numba module kernels.py).
#pragma once

#include "arrays.hpp"

namespace odt {

// Smallest q over each vertex's tets with mask set (+inf elsewhere); out has n.
void vertex_min(Tets tets, Vec<const double> q, Vec<const bool> mask, Vec<double> out);

}  // namespace odt

// Whole-mesh scans of the coordinates: the orientation of every tet
// (TetMesh.from_arrays), signed volumes and the count of flat tets
// (invariants.violations), edge lengths (quality.summarize).
#pragma once

#include <cstdint>

#include "arrays.hpp"

namespace odt {

// Sign of det(p1 - p0, p2 - p0, p3 - p0) of every tet where it is certain
// whatever the rounding (+1, -1), 0 where it is not: |det| under 1e-10 of the
// largest coordinate difference cubed, a margin far above the error of this
// triple product and of numpy's LU determinant, whose sign it must agree with.
void orientation_signs(Points points, Tets tets, Vec<std::int8_t> out, int threads);

// Signed volume of every tet (vol has tets.n) and how many are flat or
// inverted: vol <= 1e-12 * longest edge^3 (invariants.volume_floor).
std::int64_t volumes_and_flat(Points points, Tets tets, Vec<double> vol, int threads);

// Length of every edge (k, 2): sqrt(dx^2 + dy^2 + dz^2), summed in that order
// as np.linalg.norm(p[e1] - p[e0], axis=1) does, so the same bits; out has k.
void edge_lengths(Points points, Cells<2> edges, Vec<double> out, int threads);

}  // namespace odt

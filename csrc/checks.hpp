// Whole-mesh scans for the checks of TetMesh.from_arrays and
// invariants.violations: the orientation of every tet, signed volumes and the
// count of flat tets.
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

}  // namespace odt

// The worst-vertex optimisation (optimize.optimize_vertices): each listed vertex
// moves to raise the minimum quality of its star.
#pragma once

#include "angle_window.hpp"
#include "arrays.hpp"
#include "optimize_common.hpp"

namespace odt {

struct OptimizeParams {
  int metric;          // what to maximise (Metric id)
  int max_steps;       // ascent steps per vertex
  double active_gap;   // tets within this of the star's worst form the active set
  int guard;           // a second Metric id no step may lower below the limit, or -1
  double guard_floor;  // the guard's limit is min(its old star minimum, this)
  AngleWindow window;  // no step takes a dihedral angle out of it
};

// Optimise colour class after colour class, a class's vertices in parallel on
// up to `threads` threads; points are updated in place.  Returns how many
// vertices moved.  The result does not depend on `threads`.
index_t optimize_vertices(Points points, Tets tets, Stars stars, Classes classes,
                          const OptimizeParams& params, const Slide& slide,
                          int threads);

}  // namespace odt

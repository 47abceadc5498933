// The mean polish (optimize.smooth_mean_quality): each listed vertex moves to
// raise the total quality of its star, under floors on its minima.
#pragma once

#include "angle_window.hpp"
#include "arrays.hpp"
#include "optimize_common.hpp"

namespace odt {

struct PolishParams {
  int max_steps;       // ascent steps per vertex
  double floor;        // the star's minimum quality stays >= min(its old value, floor)
  double guard_floor;  // and its minimum guard >= min(its old value, guard_floor)
  AngleWindow window;  // no step takes a dihedral angle out of it
};

// Any metric and guard (Metric ids): Gauss-Seidel over vertices in the given
// order, forward-difference gradients of the star's total.  Points are updated
// in place; returns how many vertices moved.
index_t polish_mean(Points points, Tets tets, Stars stars, Vec<const index_t> vertices,
                    int metric, int guard, const PolishParams& params,
                    const Slide& slide);

// The radius ratio guarded by the dihedral sine, with the analytic gradient;
// colour class after colour class, a class's vertices in parallel on up to
// `threads` threads.  The result does not depend on `threads`.
index_t polish_rho(Points points, Tets tets, Stars stars, Classes classes,
                   const PolishParams& params, const Slide& slide, int threads);

}  // namespace odt

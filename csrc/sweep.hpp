// The ODT sweep: formula (5) (or its density-weighted form) and the legality
// check of step 2, vertex by vertex over colour classes (odt_cli/engine/odt.py).
#pragma once

#include <cstdint>

#include "angle_window.hpp"
#include "arrays.hpp"

namespace odt {

// Outcome codes per vertex (odt.py's _MOVED, _ILLEGAL, _GUARDED, _STAYED).
enum SweepOutcome : std::int8_t { MOVED = 0, ILLEGAL = 1, GUARDED = 2, STAYED = 3 };

struct SweepOptions {
  bool use_guard = false;
  double guard = 0.0;
  int threads = 1;
  // a move may not take the star's dihedral angles out of the window (or
  // farther out); shortened like a guarded move
  AngleWindow window;
};

// Gauss-Seidel sweep over colour classes (class_ptr, class_idx): each vertex of
// a class moves to its ODT position when legal; points change in place class
// after class.  density: one weight per tet (rho_T of the weighted energy), or
// n == 0 for the paper's uniform formula (5).  outcome[i] is class_idx[i]'s code.
void odt_sweep(Points points, Tets tets, Vec<const index_t> indptr,
               Vec<const index_t> indices, Vec<const index_t> class_ptr,
               Vec<const index_t> class_idx, Vec<const double> density,
               const SweepOptions& opts, Vec<std::int8_t> outcome);

// The positions the sweep would move each vertex of vertex_idx to, from the
// current points (no legality check): formula (5) when density is empty, else
// the weighted minimiser; a vertex without a positive star stays.  out: (p, 3).
void odt_targets(Points points, Tets tets, Vec<const index_t> indptr,
                 Vec<const index_t> indices, Vec<const double> density,
                 Vec<const index_t> vertex_idx, double* out, int threads);

}  // namespace odt

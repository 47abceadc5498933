// The two flip drivers of retriangulate.py (flip_to_delaunay, flip_to_quality)
// and the whole-mesh steps around them: copying the mesh into FlipMesh slots,
// the first scans, and the compaction of the result.  The scans run on
// `threads` threads (each element written by one thread, from its inputs
// only); the flip loops are serial and visit the mesh in a fixed order, so the
// result does not depend on the thread count.
#pragma once

#include <vector>

#include "angle_window.hpp"
#include "arrays.hpp"
#include "flips.hpp"

namespace odt {
namespace flip {

// Copy the mesh into `cap` >= tets.n slots; a face locked on either side is
// locked on both.  locked: 4 per tet.  Returns 0, or 1 if a corner is not in
// 0 .. n_points - 1, else 2 if a neighbour is not in -1 .. tets.n - 1, or 3
// if there are more than MAX_SLOTS points or tets (then m must not be used).
int allocate(FlipMesh& m, Tets tets, Tets nbr, const bool* locked, index_t n_points,
             index_t cap, int threads);

// Joe's flip loop toward Delaunay (guard >= 0: also never lower that metric
// below min(worst replaced tet, guard_floor); nor leave the dihedral window).  counts: N_KINDS per-kind flips.
void delaunay_loop(Points points, FlipMesh& m, index_t max_flips, int guard,
                   double guard_floor, const AngleWindow& window, int threads,
                   index_t* counts);

struct QualityOptions {
  int metric = 0;         // retriangulate.METRICS
  int objective = 0;      // retriangulate.OBJECTIVES: 0 "min", 1 "sum"
  double min_gain = 0.0;
  double floor = 0.0;     // NaN: the input's minimum quality
  double skip_above = 0.0;
  index_t max_passes = 0;
  index_t max_flips = 0;
  int guard = -1;
  double guard_floor = 0.0;
  AngleWindow window;  // no flip takes a dihedral angle out of it
};

// Shewchuk's quality flips: passes over the candidate tets (cand, one per
// input tet) trying 2-3 flips, edge removal and multi-face removal.
void quality_loop(Points points, FlipMesh& m, const bool* cand,
                  const QualityOptions& opt, int threads, index_t* counts);

// Slots 0 .. n_used - 1 to their rank among the live ones (-1 dead); returns
// the number of live tets, on `threads` threads.  remap is left empty (no
// storage) when every slot is alive.
index_t compact_remap(const FlipMesh& m, Store<index_t>& remap, int threads);

// The live tets, renumbered, into the (count, 4) / (count,) outputs; out_kept:
// an input tet never rewritten (its parent is then its own input index, its
// corners the input's row); out_survived (n_in, one per input tet): that input
// tet is one of the kept, which come out in input order.
void compact(const FlipMesh& m, const Store<index_t>& remap, Tets out_tets,
             Tets out_nbr, bool* out_locked, Vec<index_t> out_parent, bool* out_kept,
             Vec<bool> out_survived, int threads);

}  // namespace flip
}  // namespace odt

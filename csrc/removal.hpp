// Edge removal (the best triangulation of an edge's ring, Klincsek's dynamic
// programme as Shewchuk uses it) and multi-face removal (the triangles
// sandwiched between two vertices give way to the tets around the edge joining
// them), with the scoring rules of the quality driver.
//
// References: J. R. Shewchuk, "Two Discrete Optimization Algorithms for the
// Topological Improvement of Tetrahedral Meshes" (2002); G. T. Klincsek,
// "Minimal triangulations of polygonal domains", Ann. Discrete Math. 9 (1980).
#pragma once

#include "angle_window.hpp"
#include "arrays.hpp"
#include "flips.hpp"

namespace odt {
namespace flip {

// Work arrays of the ring programme.
struct RingScratch {
  double best[MAX_RING][MAX_RING];
  index_t arg[MAX_RING][MAX_RING];
};

// The best triangulation of the ring polygon ring_p[0 .. n - 1] (each triangle
// coned to v and u): by_sum false maximises the minimum quality over those
// whose every tet scores > lo (returns it, or -inf); by_sum true maximises
// sum(q - mu) over those whose every tet scores >= lo, and only one that beats
// `target` counts (returns its score, or -inf).  Writes the n - 2 triangles.
double best_ring(Points points, int metric, index_t u, index_t v,
                 const index_t* ring_p, int n, bool by_sum, double lo, double mu,
                 double target, RingScratch& w, index_t (*tris)[3]);

// Multi-face removal around the face of t omitting local k: returns the number
// n >= 3 of sandwiched triangles, su/sw their tets on each side, and the n + 2
// new tets in newv (positive if the new edge crosses the polygon); 0 if none.
// tri is (MAX_SANDWICH, 3) scratch.
int sandwich(const FlipMesh& m, index_t t, int k, index_t* su, index_t* sw,
             index_t (*tri)[3], index_t (*newv)[4]);

// Score the n_new tets of newv into q_new; whether a quality flip may make
// them, stopping at the first that rules it out ("min": every one > lo;
// "sum": every one >= lo and sum(q - shift) can still exceed target).
bool new_tets_pass(Points points, int metric, const index_t (*newv)[4], int n_new,
                   bool by_sum, double lo, double shift, double target,
                   double* q_new);

// Whether every new tet scores at least min(worst old tet, guard_floor) in
// the measure `guard`.
bool guard_holds(Points points, const FlipMesh& m, const index_t* old, int n_old,
                 const index_t (*newv)[4], int n_new, int guard, double guard_floor);

// Whether the new tets keep the dihedral window (angle_window.hpp): inside it
// where the replaced tets are, and less far out than the worst of them.
bool window_holds(Points points, const FlipMesh& m, const index_t* old, int n_old,
                  const index_t (*newv)[4], int n_new, const AngleWindow& window);

}  // namespace flip
}  // namespace odt

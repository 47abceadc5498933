// Vertex stars as CSR arrays and the greedy colouring of their vertices
// (kernels.fill_stars, kernels.greedy_colors, kernels.largest_star).
#pragma once

#include <vector>

#include "arrays.hpp"

namespace odt {

// Tet of each (vertex, slot) entry of flat (the tets array raveled), bucketed
// by vertex: a counting sort into the buckets indptr gives; out has flat.n.
// False (out partly filled) if a vertex is out of range or a bucket overflows:
// indptr does not match flat.
bool fill_stars(Vec<const index_t> flat, Vec<const index_t> indptr, Vec<index_t> out);

// Greedy colouring of vertex_idx in that order: each vertex takes the smallest
// colour no vertex of its star holds yet (colours 0..4095); colors has n, -1
// for vertices not in vertex_idx.
void greedy_colors(Vec<const index_t> indptr, Vec<const index_t> indices, Tets tets,
                   Vec<const index_t> vertex_idx, Vec<index_t> colors);

// Every edge of tets once as (lo, hi), lo <= hi, sorted by lo then hi (the
// order of np.unique of lo * n + hi); indices in [0, n).  A counting sort on
// lo, then each bucket sorted and deduplicated: linear in the tets but for the
// small per-vertex sorts.
std::vector<index_t> unique_edges(Tets tets, index_t n);

// Most tets around any of vertex_idx (CSR indptr), at least 1: the size of the
// per-vertex scratch of the colour-class drivers.
index_t largest_star(Vec<const index_t> indptr, Vec<const index_t> vertex_idx);

}  // namespace odt

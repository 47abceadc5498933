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

// Most tets around any of vertex_idx (CSR indptr), at least 1: the size of the
// per-vertex scratch of the colour-class drivers.
index_t largest_star(Vec<const index_t> indptr, Vec<const index_t> vertex_idx);

}  // namespace odt

// Vertex stars as CSR arrays and the greedy colouring of their vertices
// (kernels.fill_stars, kernels.greedy_colors, topology.color_class_arrays,
// kernels.largest_star).
#pragma once

#include <cstdint>
#include <vector>

#include "arrays.hpp"

namespace odt {

// Tet of each (vertex, slot) entry of flat (the tets array raveled), bucketed
// by vertex: a counting sort into the buckets indptr gives; out has flat.n.
// False (out partly filled) if a vertex is out of range or a bucket overflows:
// indptr does not match flat.
bool fill_stars(Vec<const index_t> flat, Vec<const index_t> indptr, Vec<index_t> out);

// The stars (CSR over the tets) the colouring walks.
struct StarsView {
  Vec<const index_t> indptr, indices;
  Tets tets;
};

// Greedy (first-fit) colouring of order, in that order: each vertex takes the
// smallest colour that no vertex of its star holds yet, i.e. no earlier vertex
// of order sharing a tet with it (colours 0..4096; 4096, the palette full,
// blocks nothing).  color (n entries) gets the colour of each vertex, -1 for
// those not in order.  False (color partly filled) if what it reads is out of
// range: a vertex of order, its star's slice of indices, a tet, a corner.
// Serial: colouring in blocks on threads and mending the seams cost more than
// this loop, a changed colour at a seam changing nearly every later colour of
// its block (1M tets: 3192 seam vertices, 69753 of 70.8k changed).
bool greedy_colors(const StarsView& stars, Vec<const index_t> order,
                   std::vector<std::int32_t>& color);

// Colour classes of order as CSR: class_ptr (colours + 1 entries, from 0) and
// class_idx (order's vertices by colour, each class in order's order).
void color_classes(const std::vector<std::int32_t>& colors, Vec<const index_t> order,
                   std::vector<index_t>& class_ptr, Vec<index_t> class_idx);

// Most tets around any of vertex_idx (CSR indptr), at least 1: the size of the
// per-vertex scratch of the colour-class drivers.
index_t largest_star(Vec<const index_t> indptr, Vec<const index_t> vertex_idx);

}  // namespace odt

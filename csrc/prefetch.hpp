// Prefetching the stars a loop over vertices reaches next.
//
// A vertex's star tets and their corners lie far apart in memory (the tets are
// sorted by their smallest vertex, the points along a Morton curve), and a
// class of a colouring holds no two neighbours, so consecutive vertices share
// little: the loops over a class ask for the rows of the star four vertices
// ahead and, two ahead, for its corners' points (whose rows are there by then).
// The six ODT sweeps at 445k tets, one thread: 8 % less CPU (the polish,
// which works longer on each vertex, gained nothing from it).
#pragma once

#include "arrays.hpp"

namespace odt {

inline void prefetch_rows(Tets tets, Vec<const index_t> indptr, Vec<const index_t> indices,
                          index_t v) {
  for (index_t j = indptr[v]; j < indptr[v + 1]; ++j) __builtin_prefetch(tets[indices[j]]);
}

inline void prefetch_corners(Points points, Tets tets, Vec<const index_t> indptr,
                             Vec<const index_t> indices, index_t v) {
  for (index_t j = indptr[v]; j < indptr[v + 1]; ++j) {
    const index_t* q = tets[indices[j]];
    for (int k = 0; k < 4; ++k) __builtin_prefetch(points[q[k]]);
  }
}

// Before working on order[i] of order[..end): the stars of order[i + 4] (rows)
// and order[i + 2] (corners).
inline void prefetch_ahead(Points points, Tets tets, Vec<const index_t> indptr,
                           Vec<const index_t> indices, Vec<const index_t> order,
                           index_t i, index_t end) {
  if (i + 4 < end) prefetch_rows(tets, indptr, indices, order[i + 4]);
  if (i + 2 < end) prefetch_corners(points, tets, indptr, indices, order[i + 2]);
}

}  // namespace odt

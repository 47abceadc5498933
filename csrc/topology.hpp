// Index-array topology of a tet mesh (topology.py and TetMesh's cached
// properties): one face-matching pass gives the neighbours and the manifold
// check, one pass over the local faces their kind (boundary, interface, listed).
#pragma once

#include <cstdint>
#include <vector>

#include "arrays.hpp"

namespace odt {

// Status bits of match_faces.
constexpr int REPEATED_VERTEX = 1;  // a tet lists one vertex twice
constexpr int SHARED_FACE = 2;      // a face of three or more tets, or a tet listed twice

// Bits of face_kinds, one byte per local face.
constexpr std::int8_t FACE_BOUNDARY = 1;   // no tet across
constexpr std::int8_t FACE_INTERFACE = 2;  // the tet across has another region
constexpr std::int8_t FACE_LISTED = 4;     // its key is in the sorted keys given

// neighbors[t][k] = the tet across the face of t that omits local vertex k, -1
// on the boundary (scipy's convention).  Faces are bucketed by their smallest
// vertex, in face order, and equal faces of a bucket meet in a hash table, so
// the result does not depend on threads.  A face of three or more tets pairs
// the first of them (by tet, then local face) with the second and every later
// one with the one before it.  Returns the status bits above (0: a manifold
// mesh with no repeated vertex and no tet listed twice).  Vertices in [0, n),
// n <= 2^31, 4 m < 2^32.
int match_faces(Tets tets, index_t n, Tets neighbors, int threads);

// The tets around every vertex as CSR arrays: indices[indptr[v] .. indptr[v+1])
// are the tets holding v, in increasing order (indptr has n + 1 entries,
// indices 4 m).  A counting sort, threaded; vertices in [0, n).
void vertex_stars(Tets tets, index_t n, Vec<index_t> indptr, Vec<index_t> indices,
                  int threads);

// Every edge of tets once as (lo, hi) pairs, lo <= hi, sorted by lo then hi
// (np.unique of the pairs): the edge uses bucketed by their lower end, each
// bucket deduplicated and sorted; vertices in [0, n), n < 2^32 - 1.  The same
// for any thread count.
std::vector<index_t> unique_edges(Tets tets, index_t n, int threads);

// Kind of every local face (m, 4) as FACE_* bits: boundary, interface (regions
// differ across it), listed (its key (a n + b) n + c, a < b < c, is in
// sorted_keys, which is sorted; n < 2097151 keeps the keys exact).
void face_kinds(Tets tets, Tets neighbors, Vec<const index_t> regions,
                Vec<const index_t> sorted_keys, index_t n, std::int8_t* out,
                int threads);

// Per vertex: bit 1 if it is in a tet, bit 2 if it is on a local face with
// face_mask (m, 4) set; out has n (all vertices in [0, n)).
void vertex_marks(Tets tets, const bool* face_mask, Vec<std::int8_t> out);

// The local faces with face_mask (m, 4) set, each as its sorted vertices,
// once, rows in increasing order (np.unique(np.sort(faces, 1), axis=0)).
std::vector<index_t> masked_faces(Tets tets, const bool* face_mask);

// The permutation that sorts keys (each in [0, n)) stably, by a counting sort:
// np.argsort(keys, kind="stable").
void stable_order(Vec<const index_t> keys, index_t n, Vec<index_t> out);

// out[i][k] = vertex_map[tets[rows[i]][k]] (numpy's vertex_map[tets[rows]]),
// in one threaded pass; out has rows.n rows.
void renumber_tets(Tets tets, Vec<const index_t> rows, Vec<const index_t> vertex_map,
                   Tets out, int threads);

}  // namespace odt

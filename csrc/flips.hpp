// The mesh the flip drivers work on, and the flips themselves (2-3, 3-2, 4-4,
// edge removal, multi-face removal all end in apply_flip).
//
// The mesh is copied into C++-owned slots with spare capacity: removed tets'
// slots go to a free list and are reused, neighbour links are kept up to date
// incrementally, and the storage grows by half when a flip could run out of
// slots (FlipMesh::grow, as retriangulate._grow did).  The capacity never
// changes a result: slots are handed out in the same order whatever it is.
#pragma once

#include <cstdint>
#include <cstring>
#include <limits>
#include <memory>

#include "arrays.hpp"
#include "flip_predicates.hpp"
#include "memory.hpp"

namespace odt {
namespace flip {

// A C++-owned array that keeps its first elements when it grows.
template <typename T>
class Store {
 public:
  // n elements left uninitialised: the caller fills them (on all threads,
  // which also spreads the first-touch page faults)
  void allocate(index_t n) { p_.reset(big_alloc<T>(static_cast<std::size_t>(n))); }
  // n >= `keep`: the first `keep` elements are kept, the rest left
  // uninitialised (never touched, so never resident until a flip takes them)
  void grow(index_t keep, index_t n) {
    std::unique_ptr<T[], BigFree> q(big_alloc<T>(static_cast<std::size_t>(n)));
    if (keep > 0) std::memcpy(q.get(), p_.get(), sizeof(T) * keep);
    p_ = std::move(q);
  }
  T* data() const { return p_.get(); }
  T& operator[](index_t i) const { return p_[i]; }

 private:
  std::unique_ptr<T[], BigFree> p_;  // big_alloc: huge pages for the slots
};

// A point or slot index in the flip slots: 32 bits halve what the copy in and
// out moves and what the loops keep in cache (allocate refuses larger meshes,
// grow never goes past the largest slot_t).
using slot_t = std::int32_t;
constexpr index_t MAX_SLOTS = std::numeric_limits<slot_t>::max();

// One tet: its corners and its neighbours on half a cache line, as the flips
// read them together.
struct alignas(32) Slot {
  slot_t v[4];   // positively oriented while alive
  slot_t nb[4];  // across the face omitting local k, -1 none
};

struct FlipMesh {
  Store<Slot> slots;
  Store<bool> lk;         // 4 per slot: that face is never removed
  Store<index_t> parent;  // input tet whose cell data the slot inherits, if !kept
  Store<bool> alive;
  Store<bool> kept;       // an input tet in its own slot, never rewritten
  Store<index_t> free;    // free list (a stack of dead slots)
  index_t cap = 0;        // slots allocated
  index_t n_used = 0;     // slots ever used (retriangulate's ctr[0])
  index_t n_free = 0;     // free-list length (ctr[1])

  slot_t* tet(index_t t) const { return slots.data()[t].v; }
  slot_t* nb(index_t t) const { return slots.data()[t].nb; }
  bool* lock(index_t t) const { return lk.data() + 4 * t; }
  // a kept slot is its own input tet (slots are numbered from the input's)
  index_t parent_of(index_t t) const { return kept[t] ? t : parent[t]; }
  // 1.5 times the capacity plus 64.  Slots from n_used on are uninitialised:
  // every loop stops at n_used, and apply_flip writes all of a slot it takes.
  void grow();
};

// Work arrays of one flip, sized for the largest (MAX_NEW new tets).
struct FlipScratch {
  index_t old[MAX_NEW];
  index_t newv[MAX_NEW][4];
  index_t ids[MAX_NEW];
  index_t outer[4 * MAX_NEW][5];  // room for every face of the old tets
  index_t match[MAX_NEW][4];
  index_t ring_t[MAX_RING + 1];
  index_t ring_p[MAX_RING + 2];
  index_t tris[MAX_RING - 2][3];
};

// Vertex of o not on the face of t omitting local k, or -1 (a duplicated tet).
inline index_t opposite_apex(const FlipMesh& m, index_t t, int k, index_t o) {
  const slot_t* q = m.tet(t);
  const index_t fa = q[(k + 1) % 4], fb = q[(k + 2) % 4], fc = q[(k + 3) % 4];
  const slot_t* r = m.tet(o);
  index_t e = -1;
  for (int s = 0; s < 4; ++s) {
    const index_t rs = r[s];
    const index_t off = -static_cast<index_t>((rs != fa) & (rs != fb) & (rs != fc));
    e = (rs & off) | (e & ~off);
  }
  return e == q[k] ? -1 : e;
}

// Local index of vertex v in tet t, or -1.
inline int local_index(const FlipMesh& m, index_t t, index_t v) {
  const slot_t* q = m.tet(t);
  for (int k = 0; k < 4; ++k) {
    if (q[k] == v) return k;
  }
  return -1;
}

// Counter index in FLIP_KINDS of removing an edge whose ring has n tets.
inline int kind_of_ring(int n) {
  if (n == 3) return 1;
  if (n == 4) return 2;
  return n - 1;  // 5 -> "5-6", 6 -> "6-8", 7 -> "7-10"
}

// Walk the tets around edge (tets[t][i], tets[t][j]); see flips.cpp.
int edge_ring(const FlipMesh& m, index_t t, int i, int j, index_t* ring_t,
              index_t* ring_p, const bool* seen, index_t limit);

// Cone each ring triangle to u and v: 2 n_tris positive tets into newv.
int ring_tets(index_t u, index_t v, const index_t* ring_p, const index_t (*tris)[3],
              int n_tris, index_t (*newv)[4]);

// Whether every one of the n_new tets has orient_scaled > VOLUME_EPS.
bool all_positive(Points points, const index_t (*newv)[4], int n_new);

// Replace tets old[:n_old] by newv[:n_new] (same cavity boundary), relinking
// neighbours; false, changing nothing, if the boundaries do not match.
bool apply_flip(FlipMesh& m, const index_t* old, int n_old, const index_t (*newv)[4],
                int n_new, FlipScratch& w);

}  // namespace flip
}  // namespace odt

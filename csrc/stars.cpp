#include "stars.hpp"

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace odt {

bool fill_stars(Vec<const index_t> flat, Vec<const index_t> indptr, Vec<index_t> out) {
  const index_t n = indptr.n - 1;
  std::vector<index_t> fill(indptr.data, indptr.data + n);
  for (index_t i = 0; i < flat.n; ++i) {
    const index_t v = flat[i];
    if (v < 0 || v >= n) return false;
    index_t& slot = fill[static_cast<std::size_t>(v)];
    if (slot < 0 || slot >= indptr[v + 1] || slot >= flat.n) return false;
    out[slot++] = i / 4;
  }
  return true;
}

// ------------------------------------------------------------------ colouring
namespace {

constexpr std::int32_t kPalette = 4096;

// The lowest clear bit of bits (not all set).
inline std::int32_t lowest_clear_bit(std::uint64_t bits) {
#if defined(__GNUC__)
  return __builtin_ctzll(~bits);
#else
  std::int32_t c = 0;
  while (bits >> c & 1) ++c;
  return c;
#endif
}

// The smallest colour in 64..kPalette that no coloured corner of v's star holds
// (colours from kPalette on hold nothing): the second walk when 0..63 are all
// taken, which no mesh of ours has needed (11 colours at 1M tets).
std::int32_t first_free_high(const StarsView& s, index_t v, const std::int32_t* color,
                             std::vector<index_t>& mark) {
  if (mark.empty()) mark.assign(kPalette, -1);
  for (index_t j = s.indptr[v]; j < s.indptr[v + 1]; ++j) {
    const index_t* q = s.tets[s.indices[j]];
    for (int k = 0; k < 4; ++k) {
      const std::int32_t c = color[q[k]];
      if (c >= 64 && c < kPalette) mark[static_cast<std::size_t>(c)] = v;
    }
  }
  std::int32_t c = 64;
  while (c < kPalette && mark[static_cast<std::size_t>(c)] == v) ++c;
  return c;
}

}  // namespace

bool greedy_colors(const StarsView& s, Vec<const index_t> order,
                   std::vector<std::int32_t>& color) {
  const auto n = static_cast<std::uint64_t>(color.size());
  const auto m = static_cast<std::uint64_t>(s.tets.n);
  std::fill(color.begin(), color.end(), -1);
  std::vector<index_t> mark;  // for first_free_high, allocated on first use
  for (index_t p = 0; p < order.n; ++p) {
    const auto v = static_cast<std::uint64_t>(order[p]);
    if (v >= n) return false;
    const index_t lo = s.indptr[v], hi = s.indptr[v + 1];
    if (lo < 0 || lo > hi || hi > s.indices.n) return false;
    // The colours 0..63 of the corners as bits, with no branch on them: whether
    // a corner is coloured yet is a coin toss, and the branch on it (the loop
    // this replaced) missed about every other time (1M tets, 141k vertices:
    // 57 -> 16 ms).  The range checks are branches that never go the other way
    // (+3 ms; a clamped index instead cost +11, a walk of its own +9).
    std::uint64_t low = 0;
    for (index_t j = lo; j < hi; ++j) {
      const index_t r = s.indices[j];
      if (static_cast<std::uint64_t>(r) >= m) return false;
      const index_t* q = s.tets[r];
      for (int k = 0; k < 4; ++k) {
        const auto u = static_cast<std::uint64_t>(q[k]);
        if (u >= n) return false;
        const auto c = static_cast<std::uint32_t>(color[u]);
        low |= std::uint64_t{c < 64} << (c & 63);  // -1 (uncoloured) sets nothing
      }
    }
    color[v] = low != ~std::uint64_t{0}
                   ? lowest_clear_bit(low)
                   : first_free_high(s, order[p], color.data(), mark);
  }
  return true;
}

void color_classes(const std::vector<std::int32_t>& colors, Vec<const index_t> order,
                   std::vector<index_t>& class_ptr, Vec<index_t> class_idx) {
  const auto color_at = [&](index_t p) {
    return static_cast<std::size_t>(colors[static_cast<std::size_t>(order[p])]);
  };
  std::size_t classes = 0;
  for (index_t p = 0; p < order.n; ++p) classes = std::max(classes, color_at(p) + 1);
  class_ptr.assign(classes + 1, 0);
  for (index_t p = 0; p < order.n; ++p) ++class_ptr[color_at(p) + 1];
  for (std::size_t c = 1; c <= classes; ++c) class_ptr[c] += class_ptr[c - 1];
  std::vector<index_t> fill(class_ptr.begin(), class_ptr.end() - 1);
  for (index_t p = 0; p < order.n; ++p) class_idx[fill[color_at(p)]++] = order[p];
}

index_t largest_star(Vec<const index_t> indptr, Vec<const index_t> vertex_idx) {
  index_t out = 1;
  for (index_t i = 0; i < vertex_idx.n; ++i) {
    const index_t v = vertex_idx[i];
    out = std::max(out, indptr[v + 1] - indptr[v]);
  }
  return out;
}

}  // namespace odt

#include "stars.hpp"

#include <algorithm>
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

void greedy_colors(Vec<const index_t> indptr, Vec<const index_t> indices, Tets tets,
                   Vec<const index_t> vertex_idx, Vec<index_t> colors) {
  constexpr index_t palette = 4096;
  for (index_t v = 0; v < colors.n; ++v) colors[v] = -1;
  // mark[c] == v: colour c is taken in v's star (no clearing between vertices)
  std::vector<index_t> mark(palette, -1);
  for (index_t i = 0; i < vertex_idx.n; ++i) {
    const index_t v = vertex_idx[i];
    for (index_t j = indptr[v]; j < indptr[v + 1]; ++j) {
      const index_t* q = tets[indices[j]];
      for (int k = 0; k < 4; ++k) {
        const index_t c = colors[q[k]];
        if (c >= 0 && c < palette) mark[static_cast<std::size_t>(c)] = v;
      }
    }
    index_t c = 0;
    while (c < palette && mark[static_cast<std::size_t>(c)] == v) ++c;
    colors[v] = c;
  }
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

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

std::vector<index_t> unique_edges(Tets tets, index_t n) {
  static constexpr int ends[6][2] = {{0, 1}, {0, 2}, {0, 3}, {1, 2}, {1, 3}, {2, 3}};
  std::vector<index_t> start(static_cast<std::size_t>(n) + 1, 0);
  for (index_t t = 0; t < tets.n; ++t)
    for (const auto& e : ends)
      ++start[static_cast<std::size_t>(std::min(tets[t][e[0]], tets[t][e[1]])) + 1];
  for (index_t v = 0; v < n; ++v) start[v + 1] += start[v];
  // hi of every edge use, bucketed by lo
  std::vector<index_t> hi(static_cast<std::size_t>(6 * tets.n));
  std::vector<index_t> fill(start.begin(), start.end() - 1);
  for (index_t t = 0; t < tets.n; ++t) {
    for (const auto& e : ends) {
      const index_t a = tets[t][e[0]], b = tets[t][e[1]];
      hi[static_cast<std::size_t>(fill[std::min(a, b)]++)] = std::max(a, b);
    }
  }
  std::vector<index_t> out;
  out.reserve(static_cast<std::size_t>(tets.n) * 3);  // ~1.2 edges per tet, twice
  for (index_t v = 0; v < n; ++v) {
    auto lo = hi.begin() + start[v], end = hi.begin() + start[v + 1];
    std::sort(lo, end);
    for (auto it = lo; it != end; ++it) {
      if (it != lo && *it == *(it - 1)) continue;
      out.push_back(v);
      out.push_back(*it);
    }
  }
  return out;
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

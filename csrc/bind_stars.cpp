// Bindings of the star and colouring kernels (stars.cpp): each checks what its
// kernel reads, releases the GIL and calls it.  Registered by bindings.cpp's
// NB_MODULE.
#include <algorithm>
#include <cstdint>
#include <string>
#include <vector>

#include "bind_util.hpp"
#include "stars.hpp"

namespace nb = nanobind;
using namespace odt::bind;

namespace {

using IndexIn = In<index_t, nb::ndim<1>>;

// True when every entry of v is in [0, n).
bool all_below(const IndexIn& v, index_t n) {
  const index_t* d = v.data();
  for (std::size_t i = 0; i < v.shape(0); ++i)
    if (d[i] < 0 || d[i] >= n) return false;
  return true;
}

// The colouring of vertex_idx (stars.cpp), its checks on the way: a ValueError
// named by what if anything it reads is out of range.
std::vector<std::int32_t> colored(const char* what, const IndexIn& indptr,
                                  const IndexIn& indices, const TetsIn& tets,
                                  const IndexIn& vertex_idx, index_t n) {
  require(n >= 0 && static_cast<index_t>(indptr.shape(0)) == n + 1,
          std::string(what) + ": indptr needs n + 1 entries");
  const odt::StarsView stars{vec_view(indptr), vec_view(indices), tets_view(tets)};
  std::vector<std::int32_t> colors(static_cast<std::size_t>(n));
  bool ok = false;
  {
    nb::gil_scoped_release release;
    ok = odt::greedy_colors(stars, vec_view(vertex_idx), colors);
  }
  require(ok, std::string(what) + ": a listed vertex, its star or a corner of its "
                                  "tets is out of range");
  return colors;
}

}  // namespace

void bind_stars(nb::module_& m) {
  m.def(
      "fill_stars",
      [](const IndexIn& flat, const IndexIn& indptr) {
        require(indptr.shape(0) >= 1, "fill_stars: indptr needs n + 1 entries");
        const index_t n = static_cast<index_t>(indptr.shape(0)) - 1;
        const index_t* ip = indptr.data();
        require(ip[0] == 0 && ip[n] == static_cast<index_t>(flat.shape(0)),
                "fill_stars: indptr must run from 0 to len(flat)");
        auto [out, view] = new_vec<index_t>(static_cast<index_t>(flat.shape(0)));
        bool ok = false;
        {
          nb::gil_scoped_release release;
          ok = odt::fill_stars(vec_view(flat), vec_view(indptr), view);
        }
        require(ok, "fill_stars: a vertex is out of range or indptr does not match "
                "the vertex counts of flat");
        return out;
      },
      nb::arg("flat"), nb::arg("indptr"),
      "Tet of each (vertex, slot) entry, bucketed by vertex (counting sort).");
  m.def(
      "greedy_colors",
      [](const IndexIn& indptr, const IndexIn& indices, const TetsIn& tets,
         const IndexIn& vertex_idx, index_t n) {
        const std::vector<std::int32_t> colors =
            colored("greedy_colors", indptr, indices, tets, vertex_idx, n);
        auto [out, view] = new_vec<index_t>(n);
        for (index_t v = 0; v < n; ++v) view[v] = colors[static_cast<std::size_t>(v)];
        return out;
      },
      nb::arg("indptr"), nb::arg("indices"), nb::arg("tets"), nb::arg("vertex_idx"),
      nb::arg("n"),
      "Greedy colour of each vertex of vertex_idx, in order, so that no two of a "
      "colour share a tet (-1 for the others).");
  m.def(
      "color_class_arrays",
      [](const IndexIn& indptr, const IndexIn& indices, const TetsIn& tets,
         const IndexIn& vertex_idx, index_t n) {
        const std::vector<std::int32_t> colors =
            colored("color_class_arrays", indptr, indices, tets, vertex_idx, n);
        const auto count = static_cast<index_t>(vertex_idx.shape(0));
        auto [class_idx, idx_view] = new_vec<index_t>(count);
        std::vector<index_t> ptr;
        odt::color_classes(colors, vec_view(vertex_idx), ptr, idx_view);
        auto [class_ptr, ptr_view] = new_vec<index_t>(static_cast<index_t>(ptr.size()));
        std::copy(ptr.begin(), ptr.end(), ptr_view.data);
        return nb::make_tuple(class_ptr, class_idx);
      },
      nb::arg("indptr"), nb::arg("indices"), nb::arg("tets"), nb::arg("vertex_idx"),
      nb::arg("n"),
      "Greedy colour classes of vertex_idx as CSR (class_ptr, class_idx): "
      "class_idx lists vertex_idx by colour, each class in vertex_idx's order.");
  m.def(
      "largest_star",
      [](const IndexIn& indptr, const IndexIn& vertex_idx) {
        require(all_below(vertex_idx, static_cast<index_t>(indptr.shape(0)) - 1),
                "largest_star: a vertex is out of range");
        return odt::largest_star(vec_view(indptr), vec_view(vertex_idx));
      },
      nb::arg("indptr"), nb::arg("vertex_idx"),
      "Most tets around any of vertex_idx (CSR indptr), at least 1.");
}

// Bindings of the topology and scan kernels (topology.cpp, scans.cpp): each
// checks its arrays' shapes and index ranges, releases the GIL and calls the
// kernel.  Registered by bindings.cpp's NB_MODULE.
#include <algorithm>
#include <cstdint>
#include <string>
#include <vector>

#include "bind_util.hpp"
#include "scans.hpp"
#include "topology.hpp"

namespace nb = nanobind;
using namespace odt::bind;

namespace {

using MaskIn = In<bool, nb::shape<-1, 4>>;
using IndexIn = In<index_t, nb::ndim<1>>;
using EdgesIn = In<index_t, nb::shape<-1, 2>>;

// Every entry of data[0, count) in [lo, hi).  (The message is built only on
// failure: a std::string per entry costs ten times the scan.)
bool all_within(const index_t* data, std::size_t count, index_t lo, index_t hi) {
  bool ok = true;
  for (std::size_t i = 0; i < count; ++i) ok &= data[i] >= lo && data[i] < hi;
  return ok;
}

void require_vertices_below(const char* name, const TetsIn& tets, index_t n) {
  if (!all_within(tets.data(), 4 * tets.shape(0), 0, n))
    require(false, std::string(name) + ": tets use a point index outside 0.." +
                       std::to_string(n - 1));
}

void require_mask(const char* name, const TetsIn& tets, const MaskIn& mask) {
  require(mask.shape(0) == tets.shape(0),
          std::string(name) + ": face_mask needs one row per tet");
}

}  // namespace

void bind_topology(nb::module_& m) {
  m.def(
      "match_faces",
      [](const TetsIn& tets, index_t n, int threads) {
        // the bucket keys pack two vertex indices as b * n + c
        require(n >= 0 && n <= (index_t{1} << 31),
                "match_faces: n must be in 0..2**31");
        require(4 * static_cast<index_t>(tets.shape(0)) < (index_t{1} << 32),
                "match_faces: at most 2**30 - 1 tets");
        require_vertices_below("match_faces", tets, n);
        const auto rows = static_cast<index_t>(tets.shape(0));
        auto [out, data] = new_mat<index_t>(rows, 4);
        int status = 0;
        {
          nb::gil_scoped_release release;
          status = odt::match_faces(tets_view(tets), n, odt::Tets{data, rows}, threads);
        }
        return nb::make_tuple(out, status);
      },
      nb::arg("tets"), nb::arg("n"), nb::arg("threads") = 1,
      "(neighbors (m, 4) int64, status): the tet across each local face (-1 on "
      "the boundary), and bit 1 if a tet repeats a vertex, bit 2 if a face has "
      "more than two tets or a tet is listed twice.");
  m.def(
      "vertex_stars",
      [](const TetsIn& tets, index_t n, int threads) {
        require(n >= 0, "vertex_stars: n must be >= 0");
        require_vertices_below("vertex_stars", tets, n);
        auto [indptr, ip] = new_vec<index_t>(n + 1);
        auto [indices, ix] = new_vec<index_t>(4 * static_cast<index_t>(tets.shape(0)));
        {
          nb::gil_scoped_release release;
          odt::vertex_stars(tets_view(tets), n, ip, ix, threads);
        }
        return nb::make_tuple(indptr, indices);
      },
      nb::arg("tets"), nb::arg("n"), nb::arg("threads") = 1,
      "(indptr (n + 1,), indices (4 m,)): the tets around each vertex, in "
      "increasing order.");
  m.def(
      "unique_edges",
      [](const TetsIn& tets, int threads) {
        const index_t* d = tets.data();
        const std::size_t count = 4 * tets.shape(0);
        index_t n = 0;
        bool negative = false;
        for (std::size_t i = 0; i < count; ++i) {
          negative |= d[i] < 0;
          n = std::max(n, d[i] + 1);
        }
        require(!negative, "unique_edges: a vertex index is negative");
        require(n < (index_t{1} << 32) - 1,
                "unique_edges: vertex indices must be < 2**32 - 1");
        std::vector<index_t> edges;
        {
          nb::gil_scoped_release release;
          edges = odt::unique_edges(tets_view(tets), n, threads);
        }
        auto [out, data] = new_mat<index_t>(static_cast<index_t>(edges.size() / 2), 2);
        std::copy(edges.begin(), edges.end(), data);
        return out;
      },
      nb::arg("tets"), nb::arg("threads") = 1,
      "(k, 2) int64: every edge of tets once, lower index first, sorted.");
  m.def(
      "face_kinds",
      [](const TetsIn& tets, const TetsIn& neighbors, const IndexIn& regions,
         const IndexIn& sorted_keys, index_t n, int threads) {
        const auto rows = static_cast<index_t>(tets.shape(0));
        require(static_cast<index_t>(neighbors.shape(0)) == rows &&
                    static_cast<index_t>(regions.shape(0)) == rows,
                "face_kinds: neighbors and regions need one row per tet");
        if (!all_within(neighbors.data(), 4 * neighbors.shape(0), -1, rows))
          require(false,
                  "face_kinds: neighbors must lie in -1.." + std::to_string(rows - 1));
        const index_t* keys = sorted_keys.data();
        const auto n_keys = static_cast<index_t>(sorted_keys.shape(0));
        require(std::is_sorted(keys, keys + n_keys),
                "face_kinds: sorted_keys must be sorted");
        require(n_keys == 0 || (n >= 0 && n < 2097151),
                "face_kinds: exact face keys need fewer than 2097151 points");
        require_vertices_below("face_kinds", tets, n);
        auto [out, data] = new_mat<std::int8_t>(rows, 4);
        {
          nb::gil_scoped_release release;
          odt::face_kinds(tets_view(tets), tets_view(neighbors), vec_view(regions),
                          vec_view(sorted_keys), n, data, threads);
        }
        return out;
      },
      nb::arg("tets"), nb::arg("neighbors"), nb::arg("regions"), nb::arg("sorted_keys"),
      nb::arg("n"), nb::arg("threads") = 1,
      "(m, 4) int8 bits per local face: 1 boundary, 2 interface (regions differ), "
      "4 listed (its face key is in sorted_keys).");
  m.def(
      "vertex_marks",
      [](const TetsIn& tets, const MaskIn& face_mask, index_t n) {
        require_mask("vertex_marks", tets, face_mask);
        require_vertices_below("vertex_marks", tets, n);
        auto [out, view] = new_vec<std::int8_t>(n);
        {
          nb::gil_scoped_release release;
          odt::vertex_marks(tets_view(tets), face_mask.data(), view);
        }
        return out;
      },
      nb::arg("tets"), nb::arg("face_mask"), nb::arg("n"),
      "(n,) int8 per vertex: bit 1 in a tet, bit 2 on a local face of face_mask.");
  m.def(
      "masked_faces",
      [](const TetsIn& tets, const MaskIn& face_mask) {
        require_mask("masked_faces", tets, face_mask);
        std::vector<index_t> rows;
        {
          nb::gil_scoped_release release;
          rows = odt::masked_faces(tets_view(tets), face_mask.data());
        }
        auto [out, data] = new_mat<index_t>(static_cast<index_t>(rows.size() / 3), 3);
        std::copy(rows.begin(), rows.end(), data);
        return out;
      },
      nb::arg("tets"), nb::arg("face_mask"),
      "(k, 3) int64: the local faces of face_mask once, vertices sorted, rows sorted.");
  m.def(
      "orientation_signs",
      [](const PointsIn& points, const TetsIn& tets, int threads) {
        require_vertices_below("orientation_signs", tets,
                               static_cast<index_t>(points.shape(0)));
        auto [out, view] = new_vec<std::int8_t>(static_cast<index_t>(tets.shape(0)));
        {
          nb::gil_scoped_release release;
          odt::orientation_signs(points_view(points), tets_view(tets), view, threads);
        }
        return out;
      },
      nb::arg("points"), nb::arg("tets"), nb::arg("threads") = 1,
      "(m,) int8: +1 / -1 where the sign of each tet's determinant is certain, 0 "
      "where it is too close to zero to tell.");
  m.def(
      "volumes_and_flat",
      [](const PointsIn& points, const TetsIn& tets, int threads) {
        require_vertices_below("volumes_and_flat", tets,
                               static_cast<index_t>(points.shape(0)));
        auto [out, view] = new_vec<double>(static_cast<index_t>(tets.shape(0)));
        std::int64_t flat = 0;
        {
          nb::gil_scoped_release release;
          flat = odt::volumes_and_flat(points_view(points), tets_view(tets), view,
                                       threads);
        }
        return nb::make_tuple(out, flat);
      },
      nb::arg("points"), nb::arg("tets"), nb::arg("threads") = 1,
      "(signed volumes (m,), count of tets with volume <= 1e-12 longest edge^3).");
  m.def(
      "stable_order",
      [](const IndexIn& keys, index_t n) {
        require(n >= 0 && all_within(keys.data(), keys.shape(0), 0, n),
                "stable_order: keys must lie in 0..n-1");
        auto [out, view] = new_vec<index_t>(static_cast<index_t>(keys.shape(0)));
        {
          nb::gil_scoped_release release;
          odt::stable_order(vec_view(keys), n, view);
        }
        return out;
      },
      nb::arg("keys"), nb::arg("n"),
      "np.argsort(keys, kind='stable') for keys in 0..n-1 (a counting sort).");
  m.def(
      "edge_lengths",
      [](const PointsIn& points, const EdgesIn& edges, int threads) {
        const auto k = static_cast<index_t>(edges.shape(0));
        require(all_within(edges.data(), 2 * edges.shape(0), 0,
                           static_cast<index_t>(points.shape(0))),
                "edge_lengths: edges use a point index out of range");
        auto [out, view] = new_vec<double>(k);
        {
          nb::gil_scoped_release release;
          odt::edge_lengths(points_view(points),
                            odt::Cells<2>{const_cast<index_t*>(edges.data()), k}, view,
                            threads);
        }
        return out;
      },
      nb::arg("points"), nb::arg("edges"), nb::arg("threads") = 1,
      "(k,) float64: the length of every edge, as np.linalg.norm gives it.");
  m.def(
      "renumber_tets",
      [](const TetsIn& tets, const IndexIn& rows,
         const IndexIn& vertex_map, int threads) {
        const auto m_in = static_cast<index_t>(tets.shape(0));
        const auto n = static_cast<index_t>(vertex_map.shape(0));
        require(all_within(rows.data(), rows.shape(0), 0, m_in),
                "renumber_tets: rows must lie in 0..len(tets)-1");
        require_vertices_below("renumber_tets", tets, n);
        const auto k = static_cast<index_t>(rows.shape(0));
        auto [out, data] = new_mat<index_t>(k, 4);
        {
          nb::gil_scoped_release release;
          odt::renumber_tets(tets_view(tets), vec_view(rows), vec_view(vertex_map),
                             odt::Tets{data, k}, threads);
        }
        return out;
      },
      nb::arg("tets"), nb::arg("rows"), nb::arg("vertex_map"), nb::arg("threads") = 1,
      "(k, 4) int64: vertex_map[tets[rows]].");
}

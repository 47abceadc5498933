// The only file that includes nanobind: it checks each array's dtype, shape and
// contiguity, turns it into a view (arrays.hpp), releases the GIL and calls the
// kernel.  One bind_<concern> function per csrc/<concern>.cpp, each in its own
// block below; new output arrays are allocated here and handed to numpy.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include <cstdint>
#include <stdexcept>
#include <string>

#include "arrays.hpp"
#include "measures.hpp"
#include "stars.hpp"
#include "sweep.hpp"

namespace nb = nanobind;
using odt::index_t;

namespace {

template <typename T, typename... Shape>
using In = nb::ndarray<const T, nb::numpy, nb::c_contig, nb::device::cpu, Shape...>;
template <typename T, typename... Shape>
using InOut = nb::ndarray<T, nb::numpy, nb::c_contig, nb::device::cpu, Shape...>;
template <typename T>
using Out = nb::ndarray<nb::numpy, T>;

using PointsIn = In<double, nb::shape<-1, 3>>;
using PointsInOut = InOut<double, nb::shape<-1, 3>>;
using TetsIn = In<index_t, nb::shape<-1, 4>>;
using FacesIn = In<index_t, nb::shape<-1, 3>>;

[[maybe_unused]] odt::Points points_view(const PointsIn& a) {
  return {const_cast<double*>(a.data()), static_cast<index_t>(a.shape(0))};
}
[[maybe_unused]] odt::Points points_view(PointsInOut& a) {
  return {a.data(), static_cast<index_t>(a.shape(0))};
}
[[maybe_unused]] odt::Tets tets_view(const TetsIn& a) {
  return {const_cast<index_t*>(a.data()), static_cast<index_t>(a.shape(0))};
}
[[maybe_unused]] odt::Faces faces_view(const FacesIn& a) {
  return {const_cast<index_t*>(a.data()), static_cast<index_t>(a.shape(0))};
}
template <typename T>
odt::Vec<const T> vec_view(const In<T, nb::ndim<1>>& a) {
  return {a.data(), static_cast<index_t>(a.shape(0))};
}

// A new 1-D numpy array of n elements, owned by the returned object.
template <typename T>
std::pair<Out<T>, odt::Vec<T>> new_vec(index_t n) {
  T* data = new T[static_cast<std::size_t>(n > 0 ? n : 1)];
  nb::capsule owner(data, [](void* p) noexcept { delete[] static_cast<T*>(p); });
  Out<T> arr(data, {static_cast<std::size_t>(n)}, owner);
  return {arr, odt::Vec<T>{data, n}};
}

// A new row-major 2-D numpy array (rows, cols), owned by the returned object.
template <typename T>
std::pair<Out<T>, T*> new_mat(index_t rows, std::size_t cols) {
  const std::size_t count = static_cast<std::size_t>(rows > 0 ? rows : 0) * cols;
  T* data = new T[count > 0 ? count : 1];
  nb::capsule owner(data, [](void* p) noexcept { delete[] static_cast<T*>(p); });
  Out<T> arr(data, {static_cast<std::size_t>(rows), cols}, owner);
  return {arr, data};
}

[[maybe_unused]] void require(bool ok, const std::string& what) {
  if (!ok) throw std::invalid_argument(what);
}

// ------------------------------------------------------------------ measures
void bind_measures(nb::module_& m) {
  m.def(
      "vertex_min",
      [](const TetsIn& tets, const In<double, nb::ndim<1>>& q,
         const In<bool, nb::ndim<1>>& mask, index_t n) {
        require(q.shape(0) == tets.shape(0) && mask.shape(0) == tets.shape(0),
                "vertex_min: q and mask need one entry per tet");
        auto [out, view] = new_vec<double>(n);
        {
          nb::gil_scoped_release release;
          odt::vertex_min(tets_view(tets), vec_view(q), vec_view(mask), view);
        }
        return out;
      },
      nb::arg("tets"), nb::arg("q"), nb::arg("mask"), nb::arg("n"),
      "Smallest q over each vertex's tets with mask set (inf elsewhere).");
  m.def(
      "tet_qualities",
      [](const PointsIn& points, const TetsIn& tets, int metric, int threads) {
        require(metric >= 0 && metric <= 3, "tet_qualities: metric id must be 0..3");
        auto [out, view] = new_vec<double>(static_cast<index_t>(tets.shape(0)));
        {
          nb::gil_scoped_release release;
          odt::tet_qualities(points_view(points), tets_view(tets), metric, view,
                             threads);
        }
        return out;
      },
      nb::arg("points"), nb::arg("tets"), nb::arg("metric"), nb::arg("threads") = 1,
      "Signed quality of every tet by metric id (kernels.METRIC_IDS).");
  m.def(
      "inverted_and_flat",
      [](const PointsIn& points, const TetsIn& tets, int threads) {
        std::int64_t inverted = 0, flat = 0;
        {
          nb::gil_scoped_release release;
          odt::inverted_and_flat(points_view(points), tets_view(tets), inverted, flat,
                                 threads);
        }
        return nb::make_tuple(inverted, flat);
      },
      nb::arg("points"), nb::arg("tets"), nb::arg("threads") = 1,
      "(clearly inverted, flat or inverted) tet counts, as invariants.volume_floor.");
  m.def(
      "tet_measures",
      [](const PointsIn& points, const TetsIn& tets, int threads) {
        auto [out, data] = new_mat<double>(static_cast<index_t>(tets.shape(0)),
                                           odt::MEASURE_COLUMNS);
        {
          nb::gil_scoped_release release;
          odt::tet_measures(points_view(points), tets_view(tets), data, threads);
        }
        return out;
      },
      nb::arg("points"), nb::arg("tets"), nb::arg("threads") = 1,
      "(m, 6) per-tet figures in the columns of kernels.MEASURE_COLUMNS.");
  m.def(
      "face_rho_bounds",
      [](const PointsIn& points, const FacesIn& faces, int threads) {
        auto [out, view] = new_vec<double>(static_cast<index_t>(faces.shape(0)));
        {
          nb::gil_scoped_release release;
          odt::face_rho_bounds(points_view(points), faces_view(faces), view, threads);
        }
        return out;
      },
      nb::arg("points"), nb::arg("faces"), nb::arg("threads") = 1,
      "The largest radius ratio any apex gives over each triangle (a lower bound).");
}

// --------------------------------------------------------------------- stars
// True when every entry of v is in [0, n).
bool all_below(const In<index_t, nb::ndim<1>>& v, index_t n) {
  const index_t* d = v.data();
  for (std::size_t i = 0; i < v.shape(0); ++i)
    if (d[i] < 0 || d[i] >= n) return false;
  return true;
}

void bind_stars(nb::module_& m) {
  m.def(
      "fill_stars",
      [](const In<index_t, nb::ndim<1>>& flat, const In<index_t, nb::ndim<1>>& indptr) {
        require(indptr.shape(0) >= 1, "fill_stars: indptr needs n + 1 entries");
        const index_t n = static_cast<index_t>(indptr.shape(0)) - 1;
        require(all_below(flat, n), "fill_stars: a vertex index is out of range");
        const index_t* ip = indptr.data();
        require(ip[0] == 0 && ip[n] == static_cast<index_t>(flat.shape(0)),
                "fill_stars: indptr must run from 0 to len(flat)");
        auto [out, view] = new_vec<index_t>(static_cast<index_t>(flat.shape(0)));
        bool ok = false;
        {
          nb::gil_scoped_release release;
          ok = odt::fill_stars(vec_view(flat), vec_view(indptr), view);
        }
        require(ok, "fill_stars: indptr does not match the vertex counts of flat");
        return out;
      },
      nb::arg("flat"), nb::arg("indptr"),
      "Tet of each (vertex, slot) entry, bucketed by vertex (counting sort).");
  m.def(
      "greedy_colors",
      [](const In<index_t, nb::ndim<1>>& indptr, const In<index_t, nb::ndim<1>>& indices,
         const TetsIn& tets, const In<index_t, nb::ndim<1>>& vertex_idx, index_t n) {
        require(static_cast<index_t>(indptr.shape(0)) == n + 1,
                "greedy_colors: indptr needs n + 1 entries");
        require(all_below(vertex_idx, n), "greedy_colors: a vertex is out of range");
        require(all_below(indices, static_cast<index_t>(tets.shape(0))),
                "greedy_colors: a star's tet is out of range");
        require(indptr.data()[n] <= static_cast<index_t>(indices.shape(0)),
                "greedy_colors: indptr runs past the end of indices");
        auto [out, view] = new_vec<index_t>(n);
        {
          nb::gil_scoped_release release;
          odt::greedy_colors(vec_view(indptr), vec_view(indices), tets_view(tets),
                             vec_view(vertex_idx), view);
        }
        return out;
      },
      nb::arg("indptr"), nb::arg("indices"), nb::arg("tets"), nb::arg("vertex_idx"),
      nb::arg("n"),
      "Greedy colour of each vertex of vertex_idx, in order, so that no two of a "
      "colour share a tet (-1 for the others).");
  m.def(
      "largest_star",
      [](const In<index_t, nb::ndim<1>>& indptr, const In<index_t, nb::ndim<1>>& vertex_idx) {
        require(all_below(vertex_idx, static_cast<index_t>(indptr.shape(0)) - 1),
                "largest_star: a vertex is out of range");
        return odt::largest_star(vec_view(indptr), vec_view(vertex_idx));
      },
      nb::arg("indptr"), nb::arg("vertex_idx"),
      "Most tets around any of vertex_idx (CSR indptr), at least 1.");
}

// --------------------------------------------------------------------- sweep
void bind_sweep(nb::module_& m) {
  m.def(
      "odt_sweep",
      [](PointsInOut& points, const TetsIn& tets, const In<index_t, nb::ndim<1>>& indptr,
         const In<index_t, nb::ndim<1>>& indices, const In<index_t, nb::ndim<1>>& class_ptr,
         const In<index_t, nb::ndim<1>>& class_idx, const In<double, nb::ndim<1>>& density,
         bool use_guard, double guard, int threads) {
        require(indptr.shape(0) == points.shape(0) + 1, "odt_sweep: indptr needs n + 1");
        require(density.shape(0) == 0 || density.shape(0) == tets.shape(0),
                "odt_sweep: density needs one value per tet (or none)");
        auto [out, view] = new_vec<std::int8_t>(static_cast<index_t>(class_idx.shape(0)));
        {
          nb::gil_scoped_release release;
          odt::odt_sweep(points_view(points), tets_view(tets), vec_view(indptr),
                         vec_view(indices), vec_view(class_ptr), vec_view(class_idx),
                         vec_view(density), odt::SweepOptions{use_guard, guard, threads},
                         view);
        }
        return out;
      },
      nb::arg("points"), nb::arg("tets"), nb::arg("indptr"), nb::arg("indices"),
      nb::arg("class_ptr"), nb::arg("class_idx"), nb::arg("density"),
      nb::arg("use_guard"), nb::arg("guard"), nb::arg("threads"),
      "Gauss-Seidel ODT sweep over colour classes; points move in place. Returns "
      "the outcome code of each class_idx entry.");
  m.def(
      "odt_targets",
      [](const PointsIn& points, const TetsIn& tets, const In<index_t, nb::ndim<1>>& indptr,
         const In<index_t, nb::ndim<1>>& indices, const In<double, nb::ndim<1>>& density,
         const In<index_t, nb::ndim<1>>& vertex_idx, int threads) {
        require(indptr.shape(0) == points.shape(0) + 1, "odt_targets: indptr needs n + 1");
        require(density.shape(0) == 0 || density.shape(0) == tets.shape(0),
                "odt_targets: density needs one value per tet (or none)");
        const index_t p = static_cast<index_t>(vertex_idx.shape(0));
        for (index_t i = 0; i < p; ++i)
          require(0 <= vertex_idx.data()[i] && vertex_idx.data()[i] < static_cast<index_t>(points.shape(0)),
                  "odt_targets: vertex index out of range");
        double* data = new double[static_cast<std::size_t>(3 * (p > 0 ? p : 1))];
        nb::capsule owner(data, [](void* q) noexcept { delete[] static_cast<double*>(q); });
        Out<double> out(data, {static_cast<std::size_t>(p), 3}, owner);
        {
          nb::gil_scoped_release release;
          odt::odt_targets(points_view(points), tets_view(tets), vec_view(indptr),
                           vec_view(indices), vec_view(density), vec_view(vertex_idx), data,
                           threads);
        }
        return out;
      },
      nb::arg("points"), nb::arg("tets"), nb::arg("indptr"), nb::arg("indices"),
      nb::arg("density"), nb::arg("vertex_idx"), nb::arg("threads"),
      "(p, 3) ODT positions of vertex_idx: formula (5), or the density-weighted "
      "minimiser.");
}

}  // namespace

NB_MODULE(_core, m) {
  m.doc() = "odt's compiled kernels (C++17); see csrc/ for one file per concern.";
  bind_measures(m);
  bind_stars(m);
  bind_sweep(m);
}

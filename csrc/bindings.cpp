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
  bind_sweep(m);
}

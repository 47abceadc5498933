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

}  // namespace

NB_MODULE(_core, m) {
  m.doc() = "odt's compiled kernels (C++17); see csrc/ for one file per concern.";
  bind_measures(m);
}

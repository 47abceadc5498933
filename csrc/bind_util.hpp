// The binding layer's array types and helpers, shared by bindings.cpp and
// bind_topology.cpp (the only files that include nanobind): input arrays are
// checked for dtype, shape and contiguity by their nanobind type, turned into
// the views of arrays.hpp, and new outputs are allocated here for numpy to own.
#pragma once

#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include <cstddef>
#include <stdexcept>
#include <string>
#include <utility>

#include "arrays.hpp"
#include "memory.hpp"

namespace odt::bind {

namespace nb = nanobind;
using odt::index_t;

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

inline odt::Points points_view(const PointsIn& a) {
  return {const_cast<double*>(a.data()), static_cast<index_t>(a.shape(0))};
}
inline odt::Points points_view(PointsInOut& a) {
  return {a.data(), static_cast<index_t>(a.shape(0))};
}
inline odt::Tets tets_view(const TetsIn& a) {
  return {const_cast<index_t*>(a.data()), static_cast<index_t>(a.shape(0))};
}
inline odt::Faces faces_view(const FacesIn& a) {
  return {const_cast<index_t*>(a.data()), static_cast<index_t>(a.shape(0))};
}
template <typename T>
odt::Vec<const T> vec_view(const In<T, nb::ndim<1>>& a) {
  return {a.data(), static_cast<index_t>(a.shape(0))};
}

// A new 1-D numpy array of n elements, owned by the returned object.
template <typename T>
std::pair<Out<T>, odt::Vec<T>> new_vec(index_t n) {
  T* data = odt::big_alloc<T>(static_cast<std::size_t>(n > 0 ? n : 0));
  nb::capsule owner(data, [](void* p) noexcept { odt::big_free(p); });
  Out<T> arr(data, {static_cast<std::size_t>(n)}, owner);
  return {arr, odt::Vec<T>{data, n}};
}

// A new row-major 2-D numpy array (rows, cols), owned by the returned object.
template <typename T>
std::pair<Out<T>, T*> new_mat(index_t rows, std::size_t cols) {
  const std::size_t count = static_cast<std::size_t>(rows > 0 ? rows : 0) * cols;
  T* data = odt::big_alloc<T>(count);
  nb::capsule owner(data, [](void* p) noexcept { odt::big_free(p); });
  Out<T> arr(data, {static_cast<std::size_t>(rows), cols}, owner);
  return {arr, data};
}

// (The const char* overload keeps a check inside a loop from building a
// std::string per call: a literal longer than 15 characters is a heap
// allocation, which made the index checks of unique_edges and star_sizes cost
// more than the kernels.)
inline void require(bool ok, const char* what) {
  if (!ok) throw std::invalid_argument(what);
}
inline void require(bool ok, const std::string& what) {
  if (!ok) throw std::invalid_argument(what);
}

}  // namespace odt::bind

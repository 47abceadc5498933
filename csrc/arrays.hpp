// Non-owning views of the engine's row-major numpy arrays.
//
// The binding layer (bindings.cpp) checks dtype, shape and contiguity and hands
// the kernels these plain views; the kernels never see nanobind.
#pragma once

#include <cstddef>
#include <cstdint>

namespace odt {

using index_t = std::int64_t;

// (n, 3) float64: points[i * 3 + c]
struct Points {
  double* data = nullptr;
  index_t n = 0;
  double* operator[](index_t i) const { return data + 3 * i; }
};

// (m, K) int64, K = 4 for tets, 3 for faces
template <int K>
struct Cells {
  index_t* data = nullptr;
  index_t n = 0;
  index_t* operator[](index_t i) const { return data + K * i; }
};
using Tets = Cells<4>;
using Faces = Cells<3>;

// (n,) of any scalar
template <typename T>
struct Vec {
  T* data = nullptr;
  index_t n = 0;
  T& operator[](index_t i) const { return data[i]; }
};

}  // namespace odt

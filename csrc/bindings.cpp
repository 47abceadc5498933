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
#include "optimize.hpp"
#include "polish.hpp"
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

// ------------------------------------------------------------------ optimize
// The worst-vertex optimisation and the mean polish (optimize.cpp, polish.cpp).
using Int8In = In<std::int8_t, nb::ndim<1>>;
using IndexIn = In<index_t, nb::ndim<1>>;
using DoubleIn = In<double, nb::ndim<1>>;

// Checks the mesh, its stars and the slide arrays once for every kernel below.
struct OptimizeInputs {
  odt::Points points;
  odt::Tets tets;
  odt::Stars stars;
  odt::Slide slide;
};

OptimizeInputs optimize_inputs(const char* name, PointsInOut& points,
                               const TetsIn& tets, const IndexIn& indptr,
                               const IndexIn& indices, const Int8In& mode,
                               const PointsIn& direction, const PointsIn& anchor,
                               const DoubleIn& cap) {
  const std::string at = std::string(name) + ": ";
  const index_t n = static_cast<index_t>(points.shape(0));
  const index_t m = static_cast<index_t>(tets.shape(0));
  require(static_cast<index_t>(indptr.shape(0)) == n + 1,
          at + "indptr needs n_points + 1 entries");
  require(static_cast<index_t>(indices.shape(0)) == 4 * m,
          at + "indices needs 4 entries per tet");
  require(static_cast<index_t>(mode.shape(0)) == n &&
              static_cast<index_t>(direction.shape(0)) == n &&
              static_cast<index_t>(anchor.shape(0)) == n &&
              static_cast<index_t>(cap.shape(0)) == n,
          at + "slide mode, direction, anchor and cap need one entry per point");
  const index_t* tv = tets.data();
  for (index_t i = 0; i < 4 * m; ++i)
    require(tv[i] >= 0 && tv[i] < n, at + "tets index a point out of range");
  const index_t* ip = indptr.data();
  require(ip[0] == 0 && ip[n] == 4 * m, at + "indptr must run from 0 to 4 n_tets");
  for (index_t v = 0; v < n; ++v)
    require(ip[v] <= ip[v + 1], at + "indptr must not decrease");
  const index_t* iv = indices.data();
  for (index_t j = 0; j < 4 * m; ++j)
    require(iv[j] >= 0 && iv[j] < m, at + "indices name a tet out of range");
  return {points_view(points), tets_view(tets),
          {vec_view(indptr), vec_view(indices)},
          {vec_view(mode), points_view(direction), points_view(anchor), vec_view(cap)}};
}

void require_vertices(const char* name, const IndexIn& vertices, index_t n) {
  const index_t* vs = vertices.data();
  for (std::size_t i = 0; i < vertices.shape(0); ++i)
    require(vs[i] >= 0 && vs[i] < n,
            std::string(name) + ": a vertex index is out of range");
}

odt::Classes classes_view(const char* name, const IndexIn& class_ptr,
                          const IndexIn& class_idx, index_t n) {
  require_vertices(name, class_idx, n);
  const index_t* cp = class_ptr.data();
  const index_t k = static_cast<index_t>(class_ptr.shape(0));
  const index_t p = static_cast<index_t>(class_idx.shape(0));
  require(k >= 1 && cp[0] == 0 && cp[k - 1] == p,
          std::string(name) + ": class_ptr must run from 0 to len(class_idx)");
  for (index_t c = 0; c + 1 < k; ++c)
    require(cp[c] <= cp[c + 1], std::string(name) + ": class_ptr must not decrease");
  return {vec_view(class_ptr), vec_view(class_idx)};
}

void require_metric(const char* name, int id, bool none_ok) {
  require((none_ok && id == -1) || (id >= 0 && id <= odt::COMBINED),
          std::string(name) + ": metric ids are 0..3 (kernels.METRIC_IDS)" +
              (none_ok ? " or -1 for no guard" : ""));
}

void bind_optimize(nb::module_& m) {
  m.def(
      "optimize_vertices",
      [](PointsInOut& points, const TetsIn& tets, const IndexIn& indptr,
         const IndexIn& indices, const IndexIn& class_ptr, const IndexIn& class_idx,
         int metric, int max_steps, double active_gap, int guard, double guard_floor,
         const Int8In& mode, const PointsIn& direction, const PointsIn& anchor,
         const DoubleIn& cap, int threads) {
        const char* name = "optimize_vertices";
        OptimizeInputs in = optimize_inputs(name, points, tets, indptr, indices, mode,
                                            direction, anchor, cap);
        const odt::Classes classes =
            classes_view(name, class_ptr, class_idx, in.points.n);
        require_metric(name, metric, false);
        require_metric(name, guard, true);
        const odt::OptimizeParams params{metric, max_steps, active_gap, guard,
                                         guard_floor};
        nb::gil_scoped_release release;
        return odt::optimize_vertices(in.points, in.tets, in.stars, classes, params,
                                      in.slide, threads);
      },
      nb::arg("points"), nb::arg("tets"), nb::arg("indptr"), nb::arg("indices"),
      nb::arg("class_ptr"), nb::arg("class_idx"), nb::arg("metric"),
      nb::arg("max_steps"), nb::arg("active_gap"), nb::arg("guard"),
      nb::arg("guard_floor"), nb::arg("slide_mode"), nb::arg("slide_direction"),
      nb::arg("slide_anchor"), nb::arg("slide_cap"), nb::arg("threads"),
      "Raise each class vertex's star minimum in place; returns how many moved.");
  m.def(
      "polish_mean",
      [](PointsInOut& points, const TetsIn& tets, const IndexIn& indptr,
         const IndexIn& indices, const IndexIn& vertices, int metric, int max_steps,
         double floor, int guard, double guard_floor, const Int8In& mode,
         const PointsIn& direction, const PointsIn& anchor, const DoubleIn& cap) {
        const char* name = "polish_mean";
        OptimizeInputs in = optimize_inputs(name, points, tets, indptr, indices, mode,
                                            direction, anchor, cap);
        require_vertices(name, vertices, in.points.n);
        require_metric(name, metric, false);
        require_metric(name, guard, false);
        const odt::PolishParams params{max_steps, floor, guard_floor};
        nb::gil_scoped_release release;
        return odt::polish_mean(in.points, in.tets, in.stars, vec_view(vertices),
                                metric, guard, params, in.slide);
      },
      nb::arg("points"), nb::arg("tets"), nb::arg("indptr"), nb::arg("indices"),
      nb::arg("vertex_idx"), nb::arg("metric"), nb::arg("max_steps"),
      nb::arg("floor"), nb::arg("guard"), nb::arg("guard_floor"),
      nb::arg("slide_mode"), nb::arg("slide_direction"), nb::arg("slide_anchor"),
      nb::arg("slide_cap"),
      "Raise each vertex's star total of metric in place (Gauss-Seidel); returns "
      "how many moved.");
  m.def(
      "polish_rho",
      [](PointsInOut& points, const TetsIn& tets, const IndexIn& indptr,
         const IndexIn& indices, const IndexIn& class_ptr, const IndexIn& class_idx,
         int max_steps, double floor, double guard_floor, const Int8In& mode,
         const PointsIn& direction, const PointsIn& anchor, const DoubleIn& cap,
         int threads) {
        const char* name = "polish_rho";
        OptimizeInputs in = optimize_inputs(name, points, tets, indptr, indices, mode,
                                            direction, anchor, cap);
        const odt::Classes classes =
            classes_view(name, class_ptr, class_idx, in.points.n);
        const odt::PolishParams params{max_steps, floor, guard_floor};
        nb::gil_scoped_release release;
        return odt::polish_rho(in.points, in.tets, in.stars, classes, params,
                               in.slide, threads);
      },
      nb::arg("points"), nb::arg("tets"), nb::arg("indptr"), nb::arg("indices"),
      nb::arg("class_ptr"), nb::arg("class_idx"), nb::arg("max_steps"),
      nb::arg("floor"), nb::arg("guard_floor"), nb::arg("slide_mode"),
      nb::arg("slide_direction"), nb::arg("slide_anchor"), nb::arg("slide_cap"),
      nb::arg("threads"),
      "Raise each class vertex's star total radius ratio in place, the dihedral "
      "sine guarded; returns how many moved.");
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
  bind_optimize(m);
  bind_sweep(m);
}

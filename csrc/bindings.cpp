// With bind_flips.cpp, bind_topology.cpp, bind_io.cpp and bind_stars.cpp, the only
// files that include nanobind: each checks every array's dtype, shape and
// contiguity, turns it into a view (arrays.hpp), releases
// the GIL and calls the kernel.  One bind_<concern> function per
// csrc/<concern>.cpp, each in its own block below; new output arrays are
// allocated here (bind_util.hpp) and handed to numpy.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include "angle_window.hpp"
#include "arrays.hpp"
#include "bind_util.hpp"
#include "fallback.hpp"
#include "measures.hpp"
#include "optimize.hpp"
#include "parallel.hpp"
#include "polish.hpp"
#include "sizes.hpp"
#include "sweep.hpp"

namespace nb = nanobind;
using odt::index_t;

namespace {

using namespace odt::bind;  // In, TetsIn, new_vec, require, ... (bind_util.hpp)

// ------------------------------------------------------------------ measures
void bind_measures(nb::module_& m) {
  m.attr("WINDOW_MARGIN") = odt::WINDOW_MARGIN;
  m.def(
      "window_excess",
      [](const PointsIn& points, const TetsIn& tets, double angle_lo, double angle_hi,
         int threads) {
        const index_t k = static_cast<index_t>(tets.shape(0));
        const index_t n = static_cast<index_t>(points.shape(0));
        for (index_t i = 0; i < 4 * k; ++i) {
          require(0 <= tets.data()[i] && tets.data()[i] < n, "index out of range");
        }
        auto [out, view] = new_vec<double>(k);
        const odt::AngleWindow w = odt::angle_window(angle_lo, angle_hi);
        const auto p = points_view(points);
        const auto t = tets_view(tets);
        {
          nb::gil_scoped_release release;
          odt::parallel_for(0, k, threads, [&](index_t i) {
            view[i] = odt::window_excess_row(p, w, t[i]);
          });
        }
        return out;
      },
      nb::arg("points"), nb::arg("tets"), nb::arg("angle_lo"), nb::arg("angle_hi"),
      nb::arg("threads") = 1,
      "How far each tet's dihedral angles leave [angle_lo, angle_hi] (radians), on "
      "the kernels' sine scale: <= 0 inside (csrc/angle_window.hpp).");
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
      "carried_qualities",
      [](const PointsIn& points, const TetsIn& tets, int metric,
         const In<double, nb::ndim<1>>& old, const In<bool, nb::ndim<1>>& kept,
         const In<bool, nb::ndim<1>>& survived, int threads) {
        require(metric >= 0 && metric <= 3, "carried_qualities: metric must be 0..3");
        const index_t n = static_cast<index_t>(tets.shape(0));
        require(static_cast<index_t>(kept.shape(0)) == n,
                "carried_qualities: one kept flag per tet");
        require(survived.shape(0) == old.shape(0),
                "carried_qualities: one survived flag per old value");
        auto [out, view] = new_vec<double>(n);
        bool ok;
        {
          nb::gil_scoped_release release;
          ok = odt::carried_qualities(points_view(points), tets_view(tets), metric,
                                      vec_view(old), vec_view(kept), vec_view(survived),
                                      view, threads);
        }
        require(ok, "carried_qualities: as many kept tets as survived ones needed");
        return out;
      },
      nb::arg("points"), nb::arg("tets"), nb::arg("metric"), nb::arg("old"),
      nb::arg("kept"), nb::arg("survived"), nb::arg("threads") = 1,
      "tet_qualities after a flip call: the kept tets take the survived ones' old.");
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
  bool ok1 = true;
  for (index_t i = 0; i < 4 * m; ++i) ok1 &= tv[i] >= 0 && tv[i] < n;
  require(ok1, at + "tets index a point out of range");
  const index_t* ip = indptr.data();
  require(ip[0] == 0 && ip[n] == 4 * m, at + "indptr must run from 0 to 4 n_tets");
  bool ok2 = true;
  for (index_t v = 0; v < n; ++v) ok2 &= ip[v] <= ip[v + 1];
  require(ok2, at + "indptr must not decrease");
  const index_t* iv = indices.data();
  bool ok3 = true;
  for (index_t j = 0; j < 4 * m; ++j) ok3 &= iv[j] >= 0 && iv[j] < m;
  require(ok3, at + "indices name a tet out of range");
  return {points_view(points), tets_view(tets),
          {vec_view(indptr), vec_view(indices)},
          {vec_view(mode), points_view(direction), points_view(anchor), vec_view(cap)}};
}

void require_vertices(const char* name, const IndexIn& vertices, index_t n) {
  const index_t* vs = vertices.data();
  bool ok = true;
  for (std::size_t i = 0; i < vertices.shape(0); ++i) ok &= vs[i] >= 0 && vs[i] < n;
  require(ok, std::string(name) + ": a vertex index is out of range");
}

odt::Classes classes_view(const char* name, const IndexIn& class_ptr,
                          const IndexIn& class_idx, index_t n) {
  require_vertices(name, class_idx, n);
  const index_t* cp = class_ptr.data();
  const index_t k = static_cast<index_t>(class_ptr.shape(0));
  const index_t p = static_cast<index_t>(class_idx.shape(0));
  require(k >= 1 && cp[0] == 0 && cp[k - 1] == p,
          std::string(name) + ": class_ptr must run from 0 to len(class_idx)");
  bool ok = true;
  for (index_t c = 0; c + 1 < k; ++c) ok &= cp[c] <= cp[c + 1];
  require(ok, std::string(name) + ": class_ptr must not decrease");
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
         const DoubleIn& cap, int threads, double angle_lo, double angle_hi) {
        const char* name = "optimize_vertices";
        OptimizeInputs in = optimize_inputs(name, points, tets, indptr, indices, mode,
                                            direction, anchor, cap);
        const odt::Classes classes =
            classes_view(name, class_ptr, class_idx, in.points.n);
        require_metric(name, metric, false);
        require_metric(name, guard, true);
        const odt::OptimizeParams params{metric,      max_steps, active_gap, guard,
                                         guard_floor, odt::angle_window(angle_lo, angle_hi)};
        nb::gil_scoped_release release;
        return odt::optimize_vertices(in.points, in.tets, in.stars, classes, params,
                                      in.slide, threads);
      },
      nb::arg("points"), nb::arg("tets"), nb::arg("indptr"), nb::arg("indices"),
      nb::arg("class_ptr"), nb::arg("class_idx"), nb::arg("metric"),
      nb::arg("max_steps"), nb::arg("active_gap"), nb::arg("guard"),
      nb::arg("guard_floor"), nb::arg("slide_mode"), nb::arg("slide_direction"),
      nb::arg("slide_anchor"), nb::arg("slide_cap"), nb::arg("threads"),
      nb::arg("angle_lo") = NAN, nb::arg("angle_hi") = NAN,
      "Raise each class vertex's star minimum in place; returns how many moved.");
  m.def(
      "polish_mean",
      [](PointsInOut& points, const TetsIn& tets, const IndexIn& indptr,
         const IndexIn& indices, const IndexIn& vertices, int metric, int max_steps,
         double floor, int guard, double guard_floor, const Int8In& mode,
         const PointsIn& direction, const PointsIn& anchor, const DoubleIn& cap,
         double angle_lo, double angle_hi) {
        const char* name = "polish_mean";
        OptimizeInputs in = optimize_inputs(name, points, tets, indptr, indices, mode,
                                            direction, anchor, cap);
        require_vertices(name, vertices, in.points.n);
        require_metric(name, metric, false);
        require_metric(name, guard, false);
        const odt::PolishParams params{max_steps, floor, guard_floor,
                                       odt::angle_window(angle_lo, angle_hi)};
        nb::gil_scoped_release release;
        return odt::polish_mean(in.points, in.tets, in.stars, vec_view(vertices),
                                metric, guard, params, in.slide);
      },
      nb::arg("points"), nb::arg("tets"), nb::arg("indptr"), nb::arg("indices"),
      nb::arg("vertex_idx"), nb::arg("metric"), nb::arg("max_steps"),
      nb::arg("floor"), nb::arg("guard"), nb::arg("guard_floor"),
      nb::arg("slide_mode"), nb::arg("slide_direction"), nb::arg("slide_anchor"),
      nb::arg("slide_cap"), nb::arg("angle_lo") = NAN, nb::arg("angle_hi") = NAN,
      "Raise each vertex's star total of metric in place (Gauss-Seidel); returns "
      "how many moved.");
  m.def(
      "polish_rho",
      [](PointsInOut& points, const TetsIn& tets, const IndexIn& indptr,
         const IndexIn& indices, const IndexIn& class_ptr, const IndexIn& class_idx,
         int max_steps, double floor, double guard_floor, const Int8In& mode,
         const PointsIn& direction, const PointsIn& anchor, const DoubleIn& cap,
         int threads, double angle_lo, double angle_hi) {
        const char* name = "polish_rho";
        OptimizeInputs in = optimize_inputs(name, points, tets, indptr, indices, mode,
                                            direction, anchor, cap);
        const odt::Classes classes =
            classes_view(name, class_ptr, class_idx, in.points.n);
        const odt::PolishParams params{max_steps, floor, guard_floor,
                                       odt::angle_window(angle_lo, angle_hi)};
        nb::gil_scoped_release release;
        return odt::polish_rho(in.points, in.tets, in.stars, classes, params,
                               in.slide, threads);
      },
      nb::arg("points"), nb::arg("tets"), nb::arg("indptr"), nb::arg("indices"),
      nb::arg("class_ptr"), nb::arg("class_idx"), nb::arg("max_steps"),
      nb::arg("floor"), nb::arg("guard_floor"), nb::arg("slide_mode"),
      nb::arg("slide_direction"), nb::arg("slide_anchor"), nb::arg("slide_cap"),
      nb::arg("threads"), nb::arg("angle_lo") = NAN, nb::arg("angle_hi") = NAN,
      "Raise each class vertex's star total radius ratio in place, the dihedral "
      "sine guarded; returns how many moved.");
}

// ------------------------------------------------------------------ fallback
// A new (n, 3) float64 numpy array, owned by the returned object.
std::pair<Out<double>, odt::Points> fallback_new_rows3(index_t n) {
  auto [arr, data] = new_mat<double>(n, 3);
  return {arr, odt::Points{data, n}};
}

// The affine star data of fallback.hpp's Star from numpy arrays, with scratch.
struct FallbackStarIn {
  odt::Star star;
  std::vector<double> scratch;
  FallbackStarIn(const PointsIn& nrm, const In<double, nb::ndim<1>>& cst,
                 const PointsIn& ssum, const In<double, nb::ndim<1>>& qsum) {
    const index_t nt = static_cast<index_t>(nrm.shape(0));
    require(cst.shape(0) == nrm.shape(0) && ssum.shape(0) == nrm.shape(0) &&
                qsum.shape(0) == nrm.shape(0),
            "fallback: nrm, cst, ssum and qsum need one row per star tet");
    scratch.assign(static_cast<std::size_t>(4 * nt + 1), 0.0);
    star.nrm = nrm.data();
    star.cst = cst.data();
    star.ssum = ssum.data();
    star.qsum = qsum.data();
    star.nt = nt;
    star.gbuf = scratch.data();
    star.dgbuf = scratch.data() + nt;
  }
};

void bind_fallback(nb::module_& m) {
  using VecIn = In<double, nb::ndim<1>>;
  using IdxIn = In<index_t, nb::ndim<1>>;
  m.def(
      "fallback_solve",
      [](const PointsIn& points, const TetsIn& tets, const IdxIn& indptr,
         const IdxIn& indices, const IdxIn& vidx, const In<double, nb::ndim<3>>& z0,
         index_t chaos_iters, index_t bfgs_iters, double alpha, double alpha_per_tet,
         double q, double vol_eps, bool require_decrease, int threads) {
        const index_t n = static_cast<index_t>(points.shape(0));
        const index_t p = static_cast<index_t>(vidx.shape(0));
        require(static_cast<index_t>(indptr.shape(0)) == n + 1,
                "fallback_solve: indptr needs n_points + 1 entries");
        require(static_cast<index_t>(z0.shape(0)) == p && z0.shape(2) == 3,
                "fallback_solve: z0 must have shape (len(vidx), starts, 3)");
        require(chaos_iters >= 0 && bfgs_iters >= 0,
                "fallback_solve: chaos_iters and bfgs_iters must be >= 0");
        for (index_t i = 0; i < p; ++i) {
          require(vidx.data()[i] >= 0 && vidx.data()[i] < n,
                  "fallback_solve: vidx contains indices outside [0, n)");
        }
        odt::FallbackOptions opt;
        opt.chaos_iters = chaos_iters;
        opt.bfgs_iters = bfgs_iters;
        opt.alpha = alpha;
        opt.alpha_per_tet = alpha_per_tet;
        opt.q = q;
        opt.vol_eps = vol_eps;
        opt.require_decrease = require_decrease;
        const odt::Vec<const double> zv{z0.data(), static_cast<index_t>(z0.size())};
        auto [pos, pos_v] = fallback_new_rows3(p);
        auto [ok, ok_v] = new_vec<bool>(p);
        auto [e0, e0_v] = new_vec<double>(p);
        auto [e1, e1_v] = new_vec<double>(p);
        {
          nb::gil_scoped_release release;
          odt::solve_fallback(points_view(points), tets_view(tets), vec_view(indptr),
                              vec_view(indices), vec_view(vidx), zv,
                              static_cast<index_t>(z0.shape(1)), opt,
                              threads > 0 ? threads : 1, pos_v, ok_v, e0_v, e1_v);
        }
        return nb::make_tuple(pos, ok, e0, e1);
      },
      nb::arg("points"), nb::arg("tets"), nb::arg("indptr"), nb::arg("indices"),
      nb::arg("vidx"), nb::arg("z0"), nb::arg("chaos_iters"), nb::arg("bfgs_iters"),
      nb::arg("alpha"), nb::arg("alpha_per_tet"), nb::arg("q"), nb::arg("vol_eps"),
      nb::arg("require_decrease"), nb::arg("threads"),
      "Constrained fallback (eqs. 8-11) of each vertex of vidx: "
      "(positions, success_mask, energy_before, energy_after).");
  m.def(
      "fallback_psi",
      [](const PointsIn& nrm, const VecIn& cst, const PointsIn& ssum, const VecIn& qsum,
         double y0, double y1, double y2, double alpha, double q) {
        FallbackStarIn in(nrm, cst, ssum, qsum);
        auto [grad, grad_v] = new_vec<double>(3);
        double energy = 0.0;
        const double psi =
            odt::psi_grad(y0, y1, y2, in.star, alpha, q, grad_v.data, &energy);
        return nb::make_tuple(psi, energy, grad);
      },
      nb::arg("nrm"), nb::arg("cst"), nb::arg("ssum"), nb::arg("qsum"), nb::arg("y0"),
      nb::arg("y1"), nb::arg("y2"), nb::arg("alpha"), nb::arg("q"),
      "psi of eq. (11), E of eq. (7) and grad psi at y for affine star data.");
  m.def(
      "fallback_bfgs",
      [](const PointsIn& nrm, const VecIn& cst, const PointsIn& ssum, const VecIn& qsum,
         const VecIn& y, double h0, index_t maxit, double alpha, double q) {
        require(y.shape(0) == 3, "fallback_bfgs: y needs 3 entries");
        require(h0 > 0.0 && maxit >= 0, "fallback_bfgs: need h0 > 0, maxit >= 0");
        FallbackStarIn in(nrm, cst, ssum, qsum);
        auto [out, out_v] = new_vec<double>(3);
        for (int a = 0; a < 3; ++a) out_v[a] = y.data()[a];
        double psi;
        {
          nb::gil_scoped_release release;
          psi = odt::bfgs(out_v.data, h0, maxit, in.star, alpha, q);
        }
        return nb::make_tuple(out, psi);
      },
      nb::arg("nrm"), nb::arg("cst"), nb::arg("ssum"), nb::arg("qsum"), nb::arg("y"),
      nb::arg("h0"), nb::arg("maxit"), nb::arg("alpha"), nb::arg("q"),
      "BFGS on psi (eq. 11) from y: (the minimiser, psi there).");
}

// --------------------------------------------------------------------- sweep
void bind_sweep(nb::module_& m) {
  m.def(
      "odt_sweep",
      [](PointsInOut& points, const TetsIn& tets, const In<index_t, nb::ndim<1>>& indptr,
         const In<index_t, nb::ndim<1>>& indices, const In<index_t, nb::ndim<1>>& class_ptr,
         const In<index_t, nb::ndim<1>>& class_idx, const In<double, nb::ndim<1>>& density,
         bool use_guard, double guard, int threads, double angle_lo, double angle_hi) {
        require(indptr.shape(0) == points.shape(0) + 1, "odt_sweep: indptr needs n + 1");
        require(density.shape(0) == 0 || density.shape(0) == tets.shape(0),
                "odt_sweep: density needs one value per tet (or none)");
        auto [out, view] = new_vec<std::int8_t>(static_cast<index_t>(class_idx.shape(0)));
        {
          nb::gil_scoped_release release;
          odt::odt_sweep(points_view(points), tets_view(tets), vec_view(indptr),
                         vec_view(indices), vec_view(class_ptr), vec_view(class_idx),
                         vec_view(density),
                         odt::SweepOptions{use_guard, guard, threads,
                                           odt::angle_window(angle_lo, angle_hi)},
                         view);
        }
        return out;
      },
      nb::arg("points"), nb::arg("tets"), nb::arg("indptr"), nb::arg("indices"),
      nb::arg("class_ptr"), nb::arg("class_idx"), nb::arg("density"),
      nb::arg("use_guard"), nb::arg("guard"), nb::arg("threads"),
      nb::arg("angle_lo") = NAN, nb::arg("angle_hi") = NAN,
      "Gauss-Seidel ODT sweep over colour classes; points move in place. Returns "
      "the outcome code of each class_idx entry. angle_lo, angle_hi: the dihedral "
      "window moves keep (radians; NaN: none).");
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
        auto [out, data] = new_mat<double>(p, 3);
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

// --------------------------------------------------------------------- sizes
void bind_sizes(nb::module_& m) {
  m.def(
      "star_sizes",
      [](const PointsIn& points, const TetsIn& tets) {
        const auto n = static_cast<index_t>(points.shape(0));
        for (index_t i = 0; i < 4 * static_cast<index_t>(tets.shape(0)); ++i)
          require(0 <= tets.data()[i] && tets.data()[i] < n, "star_sizes: tet index out of range");
        auto [out, view] = new_vec<double>(n);
        {
          nb::gil_scoped_release release;
          odt::star_sizes(points_view(points), tets_view(tets), view);
        }
        return out;
      },
      nb::arg("points"), nb::arg("tets"),
      "Edge of the regular tet of each vertex's mean tet volume (NaN: in no tet).");
  m.def(
      "smooth_over_tets",
      [](const In<double, nb::ndim<1>>& sizes, const TetsIn& tets, int rounds) {
        const auto n = static_cast<index_t>(sizes.shape(0));
        for (index_t i = 0; i < 4 * static_cast<index_t>(tets.shape(0)); ++i)
          require(0 <= tets.data()[i] && tets.data()[i] < n,
                  "smooth_over_tets: tet index out of range");
        require(rounds >= 0, "smooth_over_tets: rounds must be >= 0");
        auto [out, view] = new_vec<double>(n);
        {
          nb::gil_scoped_release release;
          odt::smooth_over_tets(vec_view(sizes), tets_view(tets), rounds, view);
        }
        return out;
      },
      nb::arg("sizes"), nb::arg("tets"), nb::arg("rounds"),
      "Rounds of averaging log h over the vertices of each vertex's tets.");
}

}  // namespace

void bind_flips(nb::module_& m);     // bind_flips.cpp
void bind_topology(nb::module_& m);  // bind_topology.cpp
void bind_io(nb::module_& m);        // bind_io.cpp
void bind_stars(nb::module_& m);     // bind_stars.cpp

NB_MODULE(_core, m) {
  m.doc() = "odt's compiled kernels (C++17); see csrc/ for one file per concern.";
  bind_measures(m);
  bind_optimize(m);
  bind_stars(m);
  bind_flips(m);
  bind_sweep(m);
  bind_sizes(m);
  bind_fallback(m);
  bind_topology(m);
  bind_io(m);
}

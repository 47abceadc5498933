// With bind_topology.cpp, the only file that includes nanobind: it checks each
// array's dtype, shape and contiguity, turns it into a view (arrays.hpp), releases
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
#include "flip_loops.hpp"
#include "flip_predicates.hpp"
#include "measures.hpp"
#include "optimize.hpp"
#include "parallel.hpp"
#include "polish.hpp"
#include "sizes.hpp"
#include "stars.hpp"
#include "removal.hpp"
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

// ------------------------------------------------------------------ flips
using LockedIn = In<bool, nb::shape<-1, 4>>;

// The flip drivers' inputs, checked: shapes, and indices in range (the kernels
// follow them without further checks).
void flip_check(const PointsIn& points, const TetsIn& tets, const TetsIn& nbr,
                const LockedIn& locked, int guard) {
  require(nbr.shape(0) == tets.shape(0) && locked.shape(0) == tets.shape(0),
          "flips: neighbors and locked need one row per tet");
  const index_t n = static_cast<index_t>(points.shape(0));
  const index_t m = static_cast<index_t>(tets.shape(0));
  bool tets_ok = true, nbr_ok = true;
  for (index_t i = 0; i < 4 * m; ++i) {
    tets_ok &= 0 <= tets.data()[i] && tets.data()[i] < n;
    nbr_ok &= -1 <= nbr.data()[i] && nbr.data()[i] < m;
  }
  require(tets_ok, "flips: tet index out of range");
  require(nbr_ok, "flips: neighbor out of range");
  require(-1 <= guard && guard < 4, "flips: guard must be -1..3");
}

// Copy the mesh into flip slots (the GIL released).
void flip_start(odt::flip::FlipMesh& mesh, const TetsIn& tets, const TetsIn& nbr,
                const LockedIn& locked, index_t cap, int threads) {
  odt::flip::allocate(mesh, tets_view(tets), tets_view(nbr), locked.data(), cap,
                      threads);
}

// (tets, neighbors, locked, parent, counts, kept, survived) of the compacted
// result of a flip call on n_in tets.
nb::tuple flip_result(const odt::flip::FlipMesh& mesh, const index_t* counts,
                      index_t n_in, int threads) {
  std::vector<index_t> remap;
  index_t count;
  {
    nb::gil_scoped_release release;
    count = odt::flip::compact_remap(mesh, remap);
  }
  auto [out_t, t] = new_mat<index_t>(count, 4);
  auto [out_nb, nbv] = new_mat<index_t>(count, 4);
  auto [out_lk, lk] = new_mat<bool>(count, 4);
  auto [out_parent, parent] = new_vec<index_t>(count);
  auto [out_kept, kept] = new_vec<bool>(count);
  auto [out_survived, survived] = new_vec<bool>(n_in);
  auto [out_counts, cv] = new_vec<index_t>(odt::flip::N_KINDS);
  for (int s = 0; s < odt::flip::N_KINDS; ++s) cv[s] = counts[s];
  {
    nb::gil_scoped_release release;
    odt::flip::compact(mesh, remap, odt::Tets{t, count}, odt::Tets{nbv, count}, lk,
                       parent, kept.data, survived, threads);
  }
  return nb::make_tuple(out_t, out_nb, out_lk, out_parent, out_counts, out_kept,
                        out_survived);
}

void bind_flips(nb::module_& m) {
  m.attr("FLIP_SINE_RHO_WEIGHT") = odt::flip::SINE_RHO_WEIGHT;
  m.attr("FLIP_VOLUME_EPS") = odt::flip::VOLUME_EPS;
  m.attr("FLIP_INSPHERE_EPS") = odt::flip::INSPHERE_EPS;
  m.attr("FLIP_COPLANAR_EPS") = odt::flip::COPLANAR_EPS;
  m.attr("FLIP_MAX_RING") = odt::flip::MAX_RING;
  m.attr("FLIP_MAX_SANDWICH") = odt::flip::MAX_SANDWICH;
  m.def(
      "flip_delaunay",
      [](const PointsIn& points, const TetsIn& tets, const TetsIn& neighbors,
         const LockedIn& locked, index_t cap, index_t max_flips, int guard,
         double guard_floor, int threads, double angle_lo, double angle_hi) {
        flip_check(points, tets, neighbors, locked, guard);
        odt::flip::FlipMesh mesh;
        index_t counts[odt::flip::N_KINDS];
        const odt::AngleWindow window = odt::angle_window(angle_lo, angle_hi);
        {
          nb::gil_scoped_release release;
          flip_start(mesh, tets, neighbors, locked, cap, threads);
          odt::flip::delaunay_loop(points_view(points), mesh, max_flips, guard,
                                   guard_floor, window, threads, counts);
        }
        return flip_result(mesh, counts, static_cast<index_t>(tets.shape(0)), threads);
      },
      nb::arg("points"), nb::arg("tets"), nb::arg("neighbors"), nb::arg("locked"),
      nb::arg("cap"), nb::arg("max_flips"), nb::arg("guard"), nb::arg("guard_floor"),
      nb::arg("threads"), nb::arg("angle_lo") = NAN, nb::arg("angle_hi") = NAN,
      "Joe's flips toward Delaunay: (tets, neighbors, locked, parent, counts, "
      "kept, survived).");
  m.def(
      "flip_quality",
      [](const PointsIn& points, const TetsIn& tets, const TetsIn& neighbors,
         const LockedIn& locked, index_t cap, const In<bool, nb::ndim<1>>& cand,
         int metric, int objective, double min_gain, double floor, double skip_above,
         index_t max_passes, index_t max_flips, int guard, double guard_floor,
         int threads, double angle_lo, double angle_hi) {
        flip_check(points, tets, neighbors, locked, guard);
        require(cand.shape(0) == tets.shape(0), "flip_quality: one cand per tet");
        require(0 <= metric && metric < 4, "flip_quality: metric must be 0..3");
        require(objective == 0 || objective == 1, "flip_quality: objective 0 or 1");
        odt::flip::QualityOptions opt;
        opt.metric = metric;
        opt.objective = objective;
        opt.min_gain = min_gain;
        opt.floor = floor;
        opt.skip_above = skip_above;
        opt.max_passes = max_passes;
        opt.max_flips = max_flips;
        opt.guard = guard;
        opt.guard_floor = guard_floor;
        opt.window = odt::angle_window(angle_lo, angle_hi);
        odt::flip::FlipMesh mesh;
        index_t counts[odt::flip::N_KINDS];
        {
          nb::gil_scoped_release release;
          flip_start(mesh, tets, neighbors, locked, cap, threads);
          odt::flip::quality_loop(points_view(points), mesh, cand.data(), opt, threads,
                                  counts);
        }
        return flip_result(mesh, counts, static_cast<index_t>(tets.shape(0)), threads);
      },
      nb::arg("points"), nb::arg("tets"), nb::arg("neighbors"), nb::arg("locked"),
      nb::arg("cap"), nb::arg("cand"), nb::arg("metric"), nb::arg("objective"),
      nb::arg("min_gain"), nb::arg("floor"), nb::arg("skip_above"),
      nb::arg("max_passes"), nb::arg("max_flips"), nb::arg("guard"),
      nb::arg("guard_floor"), nb::arg("threads"), nb::arg("angle_lo") = NAN,
      nb::arg("angle_hi") = NAN,
      "Shewchuk's quality flips: (tets, neighbors, locked, parent, counts, "
      "kept, survived).");
  // the kernels' predicates and scores, for the tests
  m.def(
      "flip_orient_scaled",
      [](const PointsIn& points, const In<index_t, nb::shape<-1, 4>>& rows) {
        const index_t k = static_cast<index_t>(rows.shape(0));
        const index_t n = static_cast<index_t>(points.shape(0));
        for (index_t i = 0; i < 4 * k; ++i) {
          require(0 <= rows.data()[i] && rows.data()[i] < n, "index out of range");
        }
        auto [out, view] = new_vec<double>(k);
        const index_t* r = rows.data();
        for (index_t i = 0; i < k; ++i) {
          view[i] = odt::flip::orient_scaled(points_view(points), r[4 * i],
                                             r[4 * i + 1], r[4 * i + 2], r[4 * i + 3]);
        }
        return out;
      },
      nb::arg("points"), nb::arg("rows"),
      "det(b - a, c - a, d - a) / l_max^3 of each row (a, b, c, d).");
  m.def(
      "flip_insphere_scaled",
      [](const PointsIn& points, const In<index_t, nb::shape<-1, 5>>& rows) {
        const index_t k = static_cast<index_t>(rows.shape(0));
        const index_t n = static_cast<index_t>(points.shape(0));
        for (index_t i = 0; i < 5 * k; ++i) {
          require(0 <= rows.data()[i] && rows.data()[i] < n, "index out of range");
        }
        auto [out, view] = new_vec<double>(k);
        const index_t* r = rows.data();
        for (index_t i = 0; i < k; ++i) {
          view[i] = odt::flip::insphere_scaled(points_view(points), r[5 * i],
                                               r[5 * i + 1], r[5 * i + 2],
                                               r[5 * i + 3], r[5 * i + 4]);
        }
        return out;
      },
      nb::arg("points"), nb::arg("rows"),
      "> 0 when e is inside the circumsphere of positive abcd, per row (a..e).");
  m.def(
      "flip_tet_quality",
      [](const PointsIn& points, int metric, index_t i0, index_t i1, index_t i2,
         index_t i3, bool check) {
        const index_t n = static_cast<index_t>(points.shape(0));
        for (index_t i : {i0, i1, i2, i3}) {
          require(0 <= i && i < n, "index out of range");
        }
        require(0 <= metric && metric < 4, "metric must be 0..3");
        const auto p = points_view(points);
        return check ? odt::flip::tet_quality(p, metric, i0, i1, i2, i3)
                     : odt::flip::quality(p, metric, i0, i1, i2, i3);
      },
      nb::arg("points"), nb::arg("metric"), nb::arg("i0"), nb::arg("i1"),
      nb::arg("i2"), nb::arg("i3"), nb::arg("check") = false,
      "The flips' signed quality of one tet (check: -inf unless safely positive).");
  m.def(
      "flip_best_ring",
      [](const PointsIn& points, int metric, index_t u, index_t v,
         const In<index_t, nb::ndim<1>>& ring_p, int n, bool by_sum, double lo,
         double mu, double target, InOut<index_t, nb::shape<-1, 3>>& tris) {
        const index_t np_ = static_cast<index_t>(points.shape(0));
        require(3 <= n && n <= odt::flip::MAX_RING, "n must be 3..MAX_RING");
        require(static_cast<index_t>(ring_p.shape(0)) >= n, "ring_p too short");
        require(static_cast<index_t>(tris.shape(0)) >= n - 2, "tris too short");
        require(0 <= metric && metric < 4, "metric must be 0..3");
        for (index_t i = 0; i < n; ++i) {
          const index_t p = ring_p.data()[i];
          require(0 <= p && p < np_, "index out of range");
        }
        require(0 <= u && u < np_ && 0 <= v && v < np_, "index out of range");
        odt::flip::RingScratch w;
        index_t out[odt::flip::MAX_RING - 2][3];
        const double got =
            odt::flip::best_ring(points_view(points), metric, u, v, ring_p.data(), n,
                                 by_sum, lo, mu, target, w, out);
        if (got > -std::numeric_limits<double>::infinity()) {
          for (int s = 0; s < n - 2; ++s) {
            for (int c = 0; c < 3; ++c) tris.data()[3 * s + c] = out[s][c];
          }
        }
        return got;
      },
      nb::arg("points"), nb::arg("metric"), nb::arg("u"), nb::arg("v"),
      nb::arg("ring_p"), nb::arg("n"), nb::arg("by_sum"), nb::arg("lo"), nb::arg("mu"),
      nb::arg("target"), nb::arg("tris"),
      "Klincsek's best ring triangulation (value, or -inf); writes tris.");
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

void bind_topology(nb::module_& m);  // bind_topology.cpp
void bind_io(nb::module_& m);        // bind_io.cpp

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

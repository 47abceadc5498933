// Bindings of the flip drivers (flip_loops.cpp, flips.cpp, removal.cpp) and
// their predicates for the tests: the inputs checked (shapes, index ranges),
// the flip slots set up on the input arrays and the loops run with the GIL
// released, the result compacted into new numpy arrays.  Registered by bindings.cpp's
// NB_MODULE.
#include <cmath>
#include <vector>

#include "angle_window.hpp"
#include "bind_util.hpp"
#include "flip_loops.hpp"
#include "flip_predicates.hpp"
#include "removal.hpp"

namespace nb = nanobind;
using namespace odt::bind;

namespace {

using LockedIn = In<bool, nb::shape<-1, 4>>;

// The flip drivers' inputs that can be checked before the mesh is set up.
void flip_shapes(const TetsIn& tets, const TetsIn& nbr, const LockedIn& locked) {
  require(nbr.shape(0) == tets.shape(0) && locked.shape(0) == tets.shape(0),
          "flips: neighbors and locked need one row per tet");
}

// Set the mesh up on the input (the GIL released), checking its indices on the
// way (the kernels follow them without further checks), and the guard.
void flip_start(odt::flip::FlipMesh& mesh, const PointsIn& points, const TetsIn& tets,
                const TetsIn& nbr, const LockedIn& locked, index_t cap, int guard,
                int threads) {
  int status;
  {
    nb::gil_scoped_release release;
    status = odt::flip::allocate(mesh, tets_view(tets), tets_view(nbr), locked.data(),
                                 static_cast<index_t>(points.shape(0)), cap, threads);
  }
  require(status != 3, "flips: at most 2^31 - 1 points and tets");
  require(status != 1, "flips: tet index out of range");
  require(status != 2, "flips: neighbor out of range");
  require(-1 <= guard && guard < 4, "flips: guard must be -1..3");
}

// (tets, neighbors, locked, parent, counts, kept, survived) of the compacted
// result of a flip call on n_in tets.
nb::tuple flip_result(const odt::flip::FlipMesh& mesh, const index_t* counts,
                      index_t n_in, int threads) {
  odt::flip::Store<index_t> remap;
  index_t count;
  {
    nb::gil_scoped_release release;
    count = odt::flip::compact_remap(mesh, remap, threads);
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

}  // namespace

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
        flip_shapes(tets, neighbors, locked);
        odt::flip::FlipMesh mesh;
        flip_start(mesh, points, tets, neighbors, locked, cap, guard, threads);
        index_t counts[odt::flip::N_KINDS];
        const odt::AngleWindow window = odt::angle_window(angle_lo, angle_hi);
        {
          nb::gil_scoped_release release;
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
        flip_shapes(tets, neighbors, locked);
        odt::flip::FlipMesh mesh;
        flip_start(mesh, points, tets, neighbors, locked, cap, guard, threads);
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
        index_t counts[odt::flip::N_KINDS];
        {
          nb::gil_scoped_release release;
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


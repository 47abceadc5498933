#include "measures.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "lanes.hpp"
#include "parallel.hpp"
#include "tet.hpp"

namespace odt {

void vertex_min(Tets tets, Vec<const double> q, Vec<const bool> mask, Vec<double> out) {
  for (index_t v = 0; v < out.n; ++v) out[v] = std::numeric_limits<double>::infinity();
  for (index_t t = 0; t < tets.n; ++t) {
    if (!mask[t]) continue;
    for (int k = 0; k < 4; ++k) {
      const index_t v = tets[t][k];
      if (q[t] < out[v]) out[v] = q[t];
    }
  }
}

namespace {

// A block of tets' corners by component: p[3 k + c][i] is coordinate c of
// corner k of the block's tet i (lanes.hpp).
constexpr index_t kBlock = 128;
struct CornerBlock {
  double p[12][kBlock];
  index_t n = 0;
  void gather(Points points, Tets tets, index_t first, index_t count) {
    n = count;
    for (index_t i = 0; i < count; ++i) {
      const index_t* c = tets[first + i];
      for (int k = 0; k < 4; ++k) {
        const double* q = points[c[k]];
        p[3 * k][i] = q[0];
        p[3 * k + 1][i] = q[1];
        p[3 * k + 2][i] = q[2];
      }
    }
  }
};

// f(block, first) for each block of kBlock tets from first, gathered, on all
// threads (the blocks are fixed, so whatever f sums per block does not depend
// on the thread count).
template <typename F>
void for_each_block(Points points, Tets tets, int threads, F&& f) {
  const index_t blocks = (tets.n + kBlock - 1) / kBlock;
  parallel_for(
      0, blocks, threads,
      [&](index_t blk) {
        thread_local CornerBlock b;
        const index_t first = blk * kBlock;
        b.gather(points, tets, first, std::min(kBlock, tets.n - first));
        f(static_cast<const CornerBlock&>(b), first);
      },
      16);
}

// out[i] = corner_quality(metric, corners of tet i) for the radius ratio, the
// min sine and their minimum, lane by lane the same bits (the mean ratio's
// cbrt is a library call: the caller keeps a plain loop for it).
template <int Metric>
__attribute__((always_inline)) inline void block_loop(const CornerBlock& b, double* __restrict out) {
  for (index_t i = 0; i < b.n; ++i) {
    const double p0[3] = {b.p[0][i], b.p[1][i], b.p[2][i]};
    const double p1[3] = {b.p[3][i], b.p[4][i], b.p[5][i]};
    const double p2[3] = {b.p[6][i], b.p[7][i], b.p[8][i]};
    const double p3[3] = {b.p[9][i], b.p[10][i], b.p[11][i]};
    out[i] = lane_quality<Metric>(p0, p1, p2, p3);
  }
}

ODT_LANES
void block_qualities(const CornerBlock& b, int metric, double* __restrict out) {
  if (metric == RADIUS_RATIO) {
    block_loop<RADIUS_RATIO>(b, out);
  } else if (metric == DIHEDRAL) {
    block_loop<DIHEDRAL>(b, out);
  } else {
    block_loop<COMBINED>(b, out);
  }
}

}  // namespace

void tet_qualities(Points points, Tets tets, int metric, Vec<double> out, int threads) {
  if (metric == MEAN_RATIO) {
    parallel_for(0, tets.n, threads, [&](index_t t) {
      const index_t* c = tets[t];
      out[t] = corner_quality(metric, points[c[0]], points[c[1]], points[c[2]],
                              points[c[3]]);
    });
    return;
  }
  for_each_block(points, tets, threads, [&](const CornerBlock& b, index_t first) {
    block_qualities(b, metric, out.data + first);
  });
}

// The k-th kept tet is the k-th survived input tet: per block of 8192 output
// and input tets the counts, their prefix sums, then each output block finds
// its first kept tet's input by a binary search over the input blocks and walks
// both in step (no parent array needed: 2 bytes a tet instead of 9).
bool carried_qualities(Points points, Tets tets, int metric, Vec<const double> old,
                       Vec<const bool> kept, Vec<const bool> survived,
                       Vec<double> out, int threads) {
  constexpr index_t B = 8192;
  const index_t n_out = (tets.n + B - 1) / B;
  const index_t n_in = (old.n + B - 1) / B;
  std::vector<index_t> first_out(static_cast<std::size_t>(n_out + 1), 0);
  std::vector<index_t> first_in(static_cast<std::size_t>(n_in + 1), 0);
  auto count = [](const bool* flag, index_t lo, index_t hi) {
    index_t c = 0;
    for (index_t i = lo; i < hi; ++i) c += flag[i] ? 1 : 0;
    return c;
  };
  parallel_for(
      0, n_out, threads,
      [&](index_t b) {
        first_out[b + 1] = count(kept.data, b * B, std::min(tets.n, (b + 1) * B));
      },
      1);
  parallel_for(
      0, n_in, threads,
      [&](index_t b) {
        first_in[b + 1] = count(survived.data, b * B, std::min(old.n, (b + 1) * B));
      },
      1);
  for (index_t b = 0; b < n_out; ++b) first_out[b + 1] += first_out[b];
  for (index_t b = 0; b < n_in; ++b) first_in[b + 1] += first_in[b];
  if (first_out[n_out] != first_in[n_in]) return false;
  parallel_for(
      0, n_out, threads,
      [&](index_t b) {
        index_t j = -1;  // input of the last kept tet seen in this block
        for (index_t t = b * B; t < std::min(tets.n, (b + 1) * B); ++t) {
          if (kept[t]) {
            if (j < 0) {
              // the input block holding survived tet number first_out[b]
              const index_t k = first_out[b];
              const index_t c =
                  std::upper_bound(first_in.begin(), first_in.end(), k) -
                  first_in.begin() - 1;
              index_t rank = first_in[c];
              for (j = c * B;; ++j) {
                if (survived[j] && rank++ == k) break;
              }
            } else {
              for (++j; !survived[j]; ++j) {
              }
            }
            out[t] = old[j];
          } else {
            const index_t* c = tets[t];
            out[t] = corner_quality(metric, points[c[0]], points[c[1]], points[c[2]],
                                    points[c[3]]);
          }
        }
      },
      1);
  return true;
}

namespace {

// How many tets of a block are clearly inverted (6 V < -floor) and flat or
// inverted (6 V <= floor), floor = 6e-12 l^3 (l the longest edge, l^3 without
// pow): counted in doubles by lane, exact far below 2^53.
ODT_LANES
void flat_counts(const CornerBlock& __restrict b, double& inverted, double& flat) {
  double ni = 0.0, nf = 0.0;
  for (index_t i = 0; i < b.n; ++i) {
    const double p0[3] = {b.p[0][i], b.p[1][i], b.p[2][i]};
    const double p1[3] = {b.p[3][i], b.p[4][i], b.p[5][i]};
    const double p2[3] = {b.p[6][i], b.p[7][i], b.p[8][i]};
    const double p3[3] = {b.p[9][i], b.p[10][i], b.p[11][i]};
    const double vol6 = corner_volume6(p0, p1, p2, p3);
    const double l2 = longest_edge2(p0, p1, p2, p3);
    const double floor = 6e-12 * (l2 * std::sqrt(l2));
    ni += vol6 < -floor ? 1.0 : 0.0;
    nf += vol6 <= floor ? 1.0 : 0.0;
  }
  inverted = ni;
  flat = nf;
}

}  // namespace

void inverted_and_flat(Points points, Tets tets, std::int64_t& inverted,
                       std::int64_t& flat, int threads) {
  // integer counts per fixed block, summed after: the same for any thread count
  const index_t blocks = (tets.n + kBlock - 1) / kBlock;
  std::vector<std::int64_t> inv(static_cast<std::size_t>(blocks), 0);
  std::vector<std::int64_t> fl(static_cast<std::size_t>(blocks), 0);
  for_each_block(points, tets, threads, [&](const CornerBlock& b, index_t first) {
    double ni, nf;
    flat_counts(b, ni, nf);
    const auto blk = static_cast<std::size_t>(first / kBlock);
    inv[blk] = static_cast<std::int64_t>(ni);
    fl[blk] = static_cast<std::int64_t>(nf);
  });
  inverted = 0;
  flat = 0;
  for (index_t b = 0; b < blocks; ++b) {
    inverted += inv[static_cast<std::size_t>(b)];
    flat += fl[static_cast<std::size_t>(b)];
  }
}

namespace {

// Pseudo-angles of two candidates for an extreme that differ by less than this
// are both measured by atan2.  r = c / (s + |c|) of the pair (s, c) = (|n_i x
// n_j|, -n_i . n_j) decreases with the angle atan2(s, c) in [0, pi], with slope
// at most 1 in magnitude (-1 / (|cos| + sin)^2), and is computed within 3e-16;
// atan2 is within 1 ulp (4.4e-16 at pi).  Two angles whose rounded atan2 could
// come out in the other order than their r are within 2 ulp of each other, so
// their computed r within 1.5e-15: under this, with room to spare.
constexpr double PSEUDO_ANGLE_TIE = 1e-14;

// The lane part of tet_measures over a block: six times the volume, the
// radius ratio, the six normal pairs' (s, c) and pseudo-angle r with whether
// r ranks (dihedral_extremes' first loop), the ODT energy share.
struct MeasureLanes {
  double vol6[kBlock], rho[kBlock], energy[kBlock];
  double s[6][kBlock], c[6][kBlock], r[6][kBlock], ranked[6][kBlock];
};

ODT_LANES
void measure_lanes(const CornerBlock& __restrict b, MeasureLanes& __restrict m) {
  for (index_t i = 0; i < b.n; ++i) {
    const double p0[3] = {b.p[0][i], b.p[1][i], b.p[2][i]};
    const double p1[3] = {b.p[3][i], b.p[4][i], b.p[5][i]};
    const double p2[3] = {b.p[6][i], b.p[7][i], b.p[8][i]};
    const double p3[3] = {b.p[9][i], b.p[10][i], b.p[11][i]};
    const double* p[4] = {p0, p1, p2, p3};
    double vol6;
    m.rho[i] = radius_ratio_and_volume(p0, p1, p2, p3, vol6);
    m.vol6[i] = vol6;
    double nrm[4][3];
    face_normals(p, nrm);
    // the pairs (u, w), u < w, in dihedral_extremes' order, and the edges'
    // squared lengths in the same order; unrolled, so the loop over lanes is
    // one body the vectoriser takes
    constexpr int PU[6] = {0, 0, 0, 1, 1, 2};
    constexpr int PW[6] = {1, 2, 3, 2, 3, 3};
#pragma GCC unroll 6
    for (int e = 0; e < 6; ++e) {
      const int u = PU[e], w = PW[e];
      const double cx = nrm[u][1] * nrm[w][2] - nrm[u][2] * nrm[w][1];
      const double cy = nrm[u][2] * nrm[w][0] - nrm[u][0] * nrm[w][2];
      const double cz = nrm[u][0] * nrm[w][1] - nrm[u][1] * nrm[w][0];
      const double dot =
          nrm[u][0] * nrm[w][0] + nrm[u][1] * nrm[w][1] + nrm[u][2] * nrm[w][2];
      const double se = std::sqrt(cx * cx + cy * cy + cz * cz);
      const double ce = -dot;
      const double den = se + std::fabs(ce);
      m.s[e][i] = se;
      m.c[e][i] = ce;
      m.r[e][i] = ce / den;
      // den - den == 0 exactly when den is finite (std::isfinite, as a select)
      m.ranked[e][i] = (den > 0.0) & (den - den == 0.0) ? 1.0 : 0.0;
    }
    double l2 = 0.0;
#pragma GCC unroll 6
    for (int e = 0; e < 6; ++e) {
      const double* a = p[PU[e]];
      const double* w = p[PW[e]];
      l2 += (a[0] - w[0]) * (a[0] - w[0]) + (a[1] - w[1]) * (a[1] - w[1]) +
            (a[2] - w[2]) * (a[2] - w[2]);
    }
    // the tet's share |V| sum(l^2) / 20 of the ODT energy (quality.odt_energies)
    m.energy[i] = std::fabs(vol6) / 6.0 * l2 / 20.0;
  }
}

// Smallest and largest of lane i's six interior dihedral angles: min and max
// of atan2(s, c) over the pairs, bit for bit, with atan2 on the pairs whose
// pseudo-angle is within PSEUDO_ANGLE_TIE of the extreme (and on any pair with
// s + |c| zero or not finite, which r cannot rank).
inline void extremes_of(const MeasureLanes& m, index_t i, double& lo, double& hi) {
  double r_max = -std::numeric_limits<double>::infinity();
  double r_min = std::numeric_limits<double>::infinity();
  for (int e = 0; e < 6; ++e) {
    if (m.ranked[e][i] != 0.0) {
      r_max = std::max(r_max, m.r[e][i]);
      r_min = std::min(r_min, m.r[e][i]);
    }
  }
  lo = std::numeric_limits<double>::infinity();
  hi = -std::numeric_limits<double>::infinity();
  for (int e = 0; e < 6; ++e) {
    const bool ranked = m.ranked[e][i] != 0.0;
    const bool small = !ranked || m.r[e][i] >= r_max - PSEUDO_ANGLE_TIE;
    const bool large = !ranked || m.r[e][i] <= r_min + PSEUDO_ANGLE_TIE;
    if (!small && !large) continue;
    const double ang = std::atan2(m.s[e][i], m.c[e][i]);
    if (small) lo = std::min(lo, ang);
    if (large) hi = std::max(hi, ang);
  }
}

}  // namespace

void tet_measures(Points points, Tets tets, double* out, int threads) {
  // interior dihedral angle = pi - angle between the outward normals, by atan2
  // as quality.dihedral_angles (accurate near 0 and pi); only the smallest and
  // largest are needed, so the six are ranked first by a pseudo-angle and
  // atan2 runs on the few that can be extreme (measure_lanes, extremes_of)
  for_each_block(points, tets, threads, [&](const CornerBlock& b, index_t first) {
    thread_local MeasureLanes m;
    measure_lanes(b, m);
    for (index_t i = 0; i < b.n; ++i) {
      double lo, hi;
      extremes_of(m, i, lo, hi);
      const double p0[3] = {b.p[0][i], b.p[1][i], b.p[2][i]};
      const double p1[3] = {b.p[3][i], b.p[4][i], b.p[5][i]};
      const double p2[3] = {b.p[6][i], b.p[7][i], b.p[8][i]};
      const double p3[3] = {b.p[9][i], b.p[10][i], b.p[11][i]};
      double* row = out + MEASURE_COLUMNS * (first + i);
      row[0] = m.vol6[i];
      row[1] = std::max(m.rho[i], 0.0);
      row[2] = lo;
      row[3] = hi;
      row[4] = std::fabs(corner_mean_ratio(p0, p1, p2, p3));
      row[5] = m.energy[i];
    }
  });
}

double best_apex_radius_ratio(const double* pa, const double* pb, const double* pc) {
  const double ux = pb[0] - pa[0], uy = pb[1] - pa[1], uz = pb[2] - pa[2];
  const double vx = pc[0] - pa[0], vy = pc[1] - pa[1], vz = pc[2] - pa[2];
  double nx = uy * vz - uz * vy, ny = uz * vx - ux * vz, nz = ux * vy - uy * vx;
  const double area2 = std::sqrt(nx * nx + ny * ny + nz * nz);
  if (area2 <= 0.0) return 0.0;
  nx = nx / area2;
  ny = ny / area2;
  nz = nz / area2;
  // D = (pa - x) . ((pb - x) x (pc - x)) = -((x - pa) . n) |n|: apex below n
  const double scale =
      std::sqrt(std::max(ux * ux + uy * uy + uz * uz, vx * vx + vy * vy + vz * vz));
  const double cx = (pa[0] + pb[0] + pc[0]) / 3.0;
  const double cy = (pa[1] + pb[1] + pc[1]) / 3.0;
  const double cz = (pa[2] + pb[2] + pc[2]) / 3.0;
  double x[3], xt[3], g[3], gt[3];
  double best = 0.0;
  for (const double h : {0.2, 0.5, 0.8, 1.5}) {
    x[0] = cx - h * scale * nx;
    x[1] = cy - h * scale * ny;
    x[2] = cz - h * scale * nz;
    double q = rho_and_gradient(x, pa, pb, pc, g);
    if (q <= 0.0) continue;
    double step = 0.1 * scale;
    // ascent along the normalised gradient: grow the step after a gain, halve
    // it after a loss, stop when no step above 1e-9 scale gains
    for (int it = 0; it < 200; ++it) {
      const double norm = std::sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2]);
      if (norm * scale < 1e-12) break;
      bool accepted = false;
      while (step > 1e-9 * scale) {
        for (int k = 0; k < 3; ++k) xt[k] = x[k] + step * g[k] / norm;
        const double qt = rho_and_gradient(xt, pa, pb, pc, gt);
        if (qt > q) {
          for (int k = 0; k < 3; ++k) {
            x[k] = xt[k];
            g[k] = gt[k];
          }
          q = qt;
          accepted = true;
          step *= 1.5;
          break;
        }
        step *= 0.5;
      }
      if (!accepted) break;
    }
    best = std::max(best, q);
  }
  return best;
}

void face_rho_bounds(Points points, Faces faces, Vec<double> out, int threads) {
  parallel_for(
      0, faces.n, threads,
      [&](index_t i) {
        const index_t* f = faces[i];
        out[i] = best_apex_radius_ratio(points[f[0]], points[f[1]], points[f[2]]);
      },
      64);
}

}  // namespace odt

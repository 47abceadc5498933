#include "scans.hpp"

#include <algorithm>
#include <cmath>
#include <vector>

#include "parallel.hpp"
#include "tet.hpp"

namespace odt {

void orientation_signs(Points points, Tets tets, Vec<std::int8_t> out, int threads) {
  parallel_for(0, tets.n, threads, [&](index_t t) {
    const index_t* c = tets[t];
    const double* p0 = points[c[0]];
    double amax = 0.0;
    for (int k = 1; k < 4; ++k) {
      const double* p = points[c[k]];
      for (int i = 0; i < 3; ++i) amax = std::max(amax, std::fabs(p[i] - p0[i]));
    }
    const double det =
        corner_volume6(p0, points[c[1]], points[c[2]], points[c[3]]);
    // LU with partial pivoting errs by at most ~1e-13 amax^3 on a 3x3
    // determinant (backward error gamma_3 |L||U|, growth <= 4, times the
    // cofactors); below 1e-90 the cube would leave the normal range
    const bool sure = amax > 1e-90 && std::fabs(det) > 1e-10 * amax * amax * amax;
    out[t] = !sure ? 0 : det > 0 ? 1 : -1;
  });
}

std::int64_t volumes_and_flat(Points points, Tets tets, Vec<double> vol, int threads) {
  // integer counts per fixed block, summed after: the same for any thread count
  constexpr index_t block = 16384;
  const index_t blocks = (tets.n + block - 1) / block;
  std::vector<std::int64_t> flat(static_cast<std::size_t>(blocks), 0);
  parallel_for(
      0, blocks, threads,
      [&](index_t b) {
        std::int64_t count = 0;
        const index_t end = std::min(tets.n, (b + 1) * block);
        for (index_t t = b * block; t < end; ++t) {
          const index_t* c = tets[t];
          const double *p0 = points[c[0]], *p1 = points[c[1]];
          const double *p2 = points[c[2]], *p3 = points[c[3]];
          const double v = corner_volume6(p0, p1, p2, p3) / 6.0;
          vol[t] = v;
          const double l2 = longest_edge2(p0, p1, p2, p3);
          if (surely_above_floor(v, 1e-12, l2)) continue;
          if (v <= 1e-12 * std::pow(l2, 1.5)) ++count;
        }
        flat[static_cast<std::size_t>(b)] = count;
      },
      1);
  std::int64_t total = 0;
  for (const auto f : flat) total += f;
  return total;
}

void edge_lengths(Points points, Cells<2> edges, Vec<double> out, int threads) {
  parallel_for(0, edges.n, threads, [&](index_t e) {
    const double* a = points[edges[e][0]];
    const double* b = points[edges[e][1]];
    const double dx = b[0] - a[0], dy = b[1] - a[1], dz = b[2] - a[2];
    out[e] = std::sqrt(dx * dx + dy * dy + dz * dz);
  });
}

}  // namespace odt

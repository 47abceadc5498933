// Sizes of a mesh as the sizing field of docs/sizes.md measures them: one pass
// over the tets for the star volumes, one per smoothing round.
#include "sizes.hpp"

#include <cmath>
#include <limits>
#include <vector>

#include "tet.hpp"

namespace odt {

void star_sizes(Points points, Tets tets, Vec<double> out) {
  std::vector<double> total(static_cast<std::size_t>(out.n), 0.0);
  std::vector<index_t> count(static_cast<std::size_t>(out.n), 0);
  for (index_t t = 0; t < tets.n; ++t) {
    const index_t* q = tets[t];
    const double vol =
        std::fabs(corner_volume6(points[q[0]], points[q[1]], points[q[2]], points[q[3]])) / 6.0;
    for (int k = 0; k < 4; ++k) {
      total[static_cast<std::size_t>(q[k])] += vol;
      count[static_cast<std::size_t>(q[k])] += 1;
    }
  }
  const double regular = 6.0 * std::sqrt(2.0);  // volume of the regular tet: l^3 / (6 sqrt 2)
  for (index_t v = 0; v < out.n; ++v) {
    const auto i = static_cast<std::size_t>(v);
    out[v] = count[i] ? std::cbrt(regular * total[i] / static_cast<double>(count[i]))
                      : std::numeric_limits<double>::quiet_NaN();
  }
}

void smooth_over_tets(Vec<const double> sizes, Tets tets, int rounds, Vec<double> out) {
  const auto n = static_cast<std::size_t>(sizes.n);
  const double tiny = std::numeric_limits<double>::min();
  std::vector<double> log_h(n), total(n);
  std::vector<index_t> count(n, 0);
  for (std::size_t v = 0; v < n; ++v) log_h[v] = std::log(std::max(sizes[static_cast<index_t>(v)], tiny));
  for (index_t t = 0; t < tets.n; ++t)
    for (int k = 0; k < 4; ++k) count[static_cast<std::size_t>(tets[t][k])] += 1;
  for (int r = 0; r < rounds; ++r) {
    std::fill(total.begin(), total.end(), 0.0);
    for (index_t t = 0; t < tets.n; ++t) {
      const index_t* q = tets[t];
      const double mean = (log_h[static_cast<std::size_t>(q[0])] + log_h[static_cast<std::size_t>(q[1])] +
                           log_h[static_cast<std::size_t>(q[2])] + log_h[static_cast<std::size_t>(q[3])]) /
                          4.0;
      for (int k = 0; k < 4; ++k) total[static_cast<std::size_t>(q[k])] += mean;
    }
    for (std::size_t v = 0; v < n; ++v)
      if (count[v] > 0) log_h[v] = total[v] / static_cast<double>(count[v]);
  }
  for (std::size_t v = 0; v < n; ++v) out[static_cast<index_t>(v)] = std::exp(log_h[v]);
}

}  // namespace odt

#include "measures.hpp"

#include <limits>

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

}  // namespace odt

// A static-partition parallel loop over [begin, end).
//
// Every iteration must be independent (a colour class, a whole-mesh scan), so the
// result does not depend on the thread count; the caller passes the count
// (``--threads``), there is no global pool.
#pragma once

#include <algorithm>
#include <thread>
#include <vector>

#include "arrays.hpp"

namespace odt {

template <typename F>
void parallel_for(index_t begin, index_t end, int threads, F&& body,
                  index_t min_per_thread = 2048) {
  const index_t n = end - begin;
  if (n <= 0) return;
  index_t t = std::max<index_t>(1, std::min<index_t>(threads, n / min_per_thread));
  if (t <= 1) {
    for (index_t i = begin; i < end; ++i) body(i);
    return;
  }
  std::vector<std::thread> pool;
  pool.reserve(static_cast<std::size_t>(t - 1));
  const index_t chunk = (n + t - 1) / t;
  for (index_t w = 1; w < t; ++w) {
    const index_t lo = begin + w * chunk, hi = std::min(end, lo + chunk);
    if (lo >= hi) break;
    pool.emplace_back([lo, hi, &body] {
      for (index_t i = lo; i < hi; ++i) body(i);
    });
  }
  for (index_t i = begin; i < std::min(end, begin + chunk); ++i) body(i);
  for (auto& th : pool) th.join();
}

}  // namespace odt

// A parallel loop over [begin, end), in blocks handed out in turn.
//
// Every iteration must be independent (a colour class, a whole-mesh scan), so the
// result does not depend on the thread count; the caller passes the count
// (``--threads``), there is no global pool.
#pragma once

#include <algorithm>
#include <atomic>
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
  // blocks handed out in turn (about 16 per thread): iterations cost unequally
  // (a boundary vertex's star against an interior one's), and a static split
  // left one thread waiting for the other
  const index_t block = std::max<index_t>(16, n / (16 * t));
  std::atomic<index_t> next{begin};
  auto work = [&] {
    for (;;) {
      const index_t lo = next.fetch_add(block, std::memory_order_relaxed);
      if (lo >= end) return;
      const index_t hi = std::min(end, lo + block);
      for (index_t i = lo; i < hi; ++i) body(i);
    }
  };
  std::vector<std::thread> pool;
  pool.reserve(static_cast<std::size_t>(t - 1));
  for (index_t w = 1; w < t; ++w) pool.emplace_back(work);
  work();
  for (auto& th : pool) th.join();
}

}  // namespace odt

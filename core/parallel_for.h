// ParallelFor: body(i) for every i in [0, n), the range cut into one contiguous chunk per thread
// (std::thread, at most hardware_concurrency and 16). For the CPU-side metric loops of
// `holocap eval` (surface distances, winding numbers, part separation); device work uses OpenCL.
//
// Example usage:
//   ParallelFor(points.size(), [&](size_t i) { out[i] = tree.Distance(points[i]); });
#pragma once

#include <algorithm>
#include <cstddef>
#include <thread>
#include <vector>

namespace holocap {

// `body` must be safe to call concurrently for different i (write disjoint elements; note that
// std::vector<bool> elements are not disjoint).
template <typename Body>
void ParallelFor(size_t n, const Body& body) {
  const size_t threads = std::clamp<size_t>(std::thread::hardware_concurrency(), 1, 16);
  const size_t chunk = (n + threads - 1) / threads;
  std::vector<std::thread> pool;
  for (size_t t = 0; t < threads; ++t) {
    const size_t begin = t * chunk, end = std::min(n, begin + chunk);
    if (begin >= end) break;
    pool.emplace_back([&body, begin, end] {
      for (size_t i = begin; i < end; ++i) body(i);
    });
  }
  for (std::thread& th : pool) th.join();
}

}  // namespace holocap

// Internal: a minimal fork-join loop over [0, n) in chunks, on `threads` std::threads (the calling
// thread is one of them). Work is handed out dynamically, so uneven items balance.
#pragma once

#include <algorithm>
#include <atomic>
#include <functional>
#include <thread>
#include <vector>

namespace rgbd::internal {

inline int ResolveThreads(int requested) {
  if (requested > 0) return requested;
  const unsigned hardware = std::thread::hardware_concurrency();
  return hardware == 0 ? 1 : static_cast<int>(hardware);
}

// Calls body(begin, end, worker) for disjoint chunks covering [0, n); worker is in [0, threads).
inline void ParallelFor(int n, int threads, int chunk,
                        const std::function<void(int, int, int)>& body) {
  if (n <= 0) return;
  chunk = std::max(1, chunk);
  threads = std::max(1, std::min(threads, (n + chunk - 1) / chunk));
  if (threads == 1) {
    body(0, n, 0);
    return;
  }
  std::atomic<int> next{0};
  auto run = [&](int worker) {
    while (true) {
      const int begin = next.fetch_add(chunk);
      if (begin >= n) break;
      body(begin, std::min(n, begin + chunk), worker);
    }
  };
  std::vector<std::thread> pool;
  pool.reserve(threads - 1);
  for (int worker = 1; worker < threads; ++worker) pool.emplace_back(run, worker);
  run(0);
  for (std::thread& thread : pool) thread.join();
}

}  // namespace rgbd::internal

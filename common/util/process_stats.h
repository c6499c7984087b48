// Process measurements for report.json: peak resident set size and a monotonic stopwatch.
#pragma once

#include <chrono>

namespace rgbd {

// Peak resident set size of this process so far, in MiB (VmHWM of /proc/self/status; 0 if unknown).
double PeakRssMb();

// Monotonic wall-clock stopwatch.
class Stopwatch {
 public:
  Stopwatch() : start_(std::chrono::steady_clock::now()) {}
  void Restart() { start_ = std::chrono::steady_clock::now(); }
  double Seconds() const {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  }

 private:
  std::chrono::steady_clock::time_point start_;
};

}  // namespace rgbd

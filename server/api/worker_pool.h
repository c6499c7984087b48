// Local worker processes: `rgbd-worker --server ADDR` children with the token in their
// environment (RGBD_TOKEN, never on the command line, where every local user can read it),
// restarted with a back-off when they die, SIGTERM'ed (then SIGKILL'ed after a grace period) on
// Stop().
#pragma once

#include <sys/types.h>

#include <atomic>
#include <condition_variable>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

namespace rgbd::server {

class WorkerPool {
 public:
  // Starts `count` children of `binary` (nothing when the binary is missing: a warning).
  WorkerPool(std::string binary, std::string server_address, std::string token, int count);
  ~WorkerPool();
  void Stop();
  // Pids of the children now running (for tests).
  std::vector<pid_t> pids();

 private:
  pid_t Spawn(int slot);
  void Supervise();

  std::string binary_;
  std::string address_;
  std::string token_;
  std::mutex mutex_;
  std::condition_variable cv_;
  std::vector<pid_t> pids_;
  std::atomic<bool> stopping_{false};
  std::thread thread_;
};

}  // namespace rgbd::server

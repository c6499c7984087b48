#include "server/api/worker_pool.h"

#include <signal.h>
#include <spdlog/spdlog.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

namespace rgbd::server {

WorkerPool::WorkerPool(std::string binary, std::string server_address, std::string token, int count)
    : binary_(std::move(binary)), address_(std::move(server_address)), token_(std::move(token)) {
  if (count <= 0) return;
  if (::access(binary_.c_str(), X_OK) != 0) {
    spdlog::warn("worker binary {} not found or not executable: running without local workers", binary_);
    return;
  }
  pids_.assign(count, -1);
  for (int i = 0; i < count; ++i) pids_[i] = Spawn(i);
  thread_ = std::thread([this] { Supervise(); });
}

WorkerPool::~WorkerPool() { Stop(); }

pid_t WorkerPool::Spawn(int slot) {
  // The child's environment is built before the fork: the server runs many threads, and after
  // fork() only async-signal-safe calls are safe in the child (setenv() allocates; a malloc()
  // lock held by another thread at the fork would deadlock the child before its exec).
  const std::string id_entry = "RGBD_WORKER_ID=local-" + std::to_string(::getpid()) + "-" + std::to_string(slot);
  // The token goes in the environment, never in argv: any local user reads /proc/PID/cmdline,
  // while /proc/PID/environ is readable only by the worker's own user (and root).
  const std::string token_entry = "RGBD_TOKEN=" + token_;
  std::vector<char*> env;
  for (char** e = environ; *e != nullptr; ++e) {
    const std::string_view entry(*e);
    if (entry.starts_with("RGBD_WORKER_ID=") || entry.starts_with("RGBD_TOKEN=")) continue;
    env.push_back(*e);
  }
  env.push_back(const_cast<char*>(id_entry.c_str()));
  env.push_back(const_cast<char*>(token_entry.c_str()));
  env.push_back(nullptr);
  const pid_t parent = ::getpid();
  pid_t pid = ::fork();
  if (pid == 0) {
    // A local worker dies with its server (kill -9 included): its token is revoked at the next
    // start anyway, and the restarted server's own workers take the job once its lease expires.
    ::prctl(PR_SET_PDEATHSIG, SIGKILL);
    if (::getppid() != parent) ::_exit(0);  // the server died before prctl took effect
    // Child: default signal dispositions and mask, then exec.
    sigset_t all;
    sigemptyset(&all);
    ::sigprocmask(SIG_SETMASK, &all, nullptr);
    char* const argv[] = {const_cast<char*>(binary_.c_str()), const_cast<char*>("--server"),
                          const_cast<char*>(address_.c_str()), nullptr};
    ::execve(binary_.c_str(), argv, env.data());
    ::_exit(127);
  }
  if (pid < 0) {
    spdlog::error("fork failed for worker {}", slot);
  } else {
    spdlog::info("started worker {} (pid {})", slot, pid);
  }
  return pid;
}

void WorkerPool::Supervise() {
  std::vector<std::chrono::steady_clock::time_point> restart_at(pids_.size());
  std::vector<int> failures(pids_.size(), 0);
  std::unique_lock lock(mutex_);
  while (!stopping_) {
    for (size_t i = 0; i < pids_.size(); ++i) {
      if (pids_[i] > 0) {
        int status = 0;
        pid_t r = ::waitpid(pids_[i], &status, WNOHANG);
        if (r == pids_[i]) {
          spdlog::warn("worker {} (pid {}) exited ({}), restarting", i, pids_[i],
                       WIFEXITED(status) ? "code " + std::to_string(WEXITSTATUS(status))
                                         : "signal " + std::to_string(WTERMSIG(status)));
          pids_[i] = -1;
          failures[i] = std::min(failures[i] + 1, 6);
          restart_at[i] = std::chrono::steady_clock::now() + std::chrono::milliseconds(250 << failures[i]);
        }
      } else if (std::chrono::steady_clock::now() >= restart_at[i]) {
        pids_[i] = Spawn(static_cast<int>(i));
      }
    }
    cv_.wait_for(lock, std::chrono::milliseconds(200));
  }
}

void WorkerPool::Stop() {
  {
    std::lock_guard lock(mutex_);
    if (stopping_.exchange(true)) return;
  }
  cv_.notify_all();
  if (thread_.joinable()) thread_.join();
  for (pid_t pid : pids_) {
    if (pid > 0) ::kill(pid, SIGTERM);
  }
  auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(5);
  for (pid_t& pid : pids_) {
    if (pid <= 0) continue;
    while (true) {
      int status = 0;
      if (::waitpid(pid, &status, WNOHANG) == pid) break;
      if (std::chrono::steady_clock::now() > deadline) {
        ::kill(pid, SIGKILL);
        ::waitpid(pid, &status, 0);
        break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    pid = -1;
  }
}

std::vector<pid_t> WorkerPool::pids() {
  std::lock_guard lock(mutex_);
  return pids_;
}

}  // namespace rgbd::server

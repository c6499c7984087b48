// A child process for the integration tests: the real rgbd-server, rgbd-worker and rgbd
// binaries, with stdout readable line by line (optionally with a deadline) and stderr appended
// to a log file.
//
// Why a class of its own: the tests fork from a process that already runs many threads (gRPC's
// pollers, upload threads). After fork() only async-signal-safe calls are safe in the child;
// one malloc() there deadlocks for good if another thread held an allocator lock at the fork
// (GCC 12's AddressSanitizer allocator has no fork handler, so under the sanitizer stage this
// happened: server_crash_test's restarted server never exec'd and the test ran into its 300 s
// timeout). So everything the child needs — argv, the log file's descriptor — is made before
// the fork, and the child only calls dup2, execv and _exit.
#pragma once

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <string>
#include <vector>

namespace rgbd::subprocess {

class Process {
 public:
  Process() = default;
  Process(const Process&) = delete;
  Process& operator=(const Process&) = delete;
  ~Process() {
    Kill(SIGKILL);
    CloseOut();
  }

  // Starts argv[0] with `argv`; stdout goes to a pipe read by ReadLine, stderr is appended to
  // `stderr_path`.
  bool Start(const std::vector<std::string>& argv, const std::string& stderr_path = "/dev/null") {
    if (argv.empty() || pid_ > 0) return false;
    std::vector<char*> args;
    args.reserve(argv.size() + 1);
    for (const std::string& a : argv) args.push_back(const_cast<char*>(a.c_str()));
    args.push_back(nullptr);
    // O_CLOEXEC everywhere: a descriptor meant for this child must not leak into the next one
    // (a leaked pipe write end keeps the parent's ReadLine from ever seeing EOF).
    const int err = ::open(stderr_path.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
    int out[2];
    if (::pipe2(out, O_CLOEXEC) != 0) {
      if (err >= 0) ::close(err);
      return false;
    }
    pid_ = ::fork();
    if (pid_ == 0) {
      // dup2 clears O_CLOEXEC on the new descriptor; only async-signal-safe calls from here.
      ::dup2(out[1], STDOUT_FILENO);
      if (err >= 0) ::dup2(err, STDERR_FILENO);
      ::execv(args[0], args.data());
      ::_exit(127);
    }
    ::close(out[1]);
    if (err >= 0) ::close(err);
    if (pid_ < 0) {
      ::close(out[0]);
      return false;
    }
    out_ = out[0];
    buffer_.clear();
    return true;
  }

  // The next stdout line (without newline). False at EOF, or when `timeout` (if positive)
  // passes first.
  bool ReadLine(std::string* line, std::chrono::milliseconds timeout = std::chrono::milliseconds(-1)) {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    for (;;) {
      const size_t newline = buffer_.find('\n');
      if (newline != std::string::npos) {
        line->assign(buffer_, 0, newline);
        buffer_.erase(0, newline + 1);
        if (!line->empty() && line->back() == '\r') line->pop_back();
        return true;
      }
      if (out_ < 0) return false;
      int wait_ms = -1;
      if (timeout.count() >= 0) {
        const auto left =
            std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
        if (left.count() <= 0) return false;
        wait_ms = static_cast<int>(left.count());
      }
      pollfd fd{out_, POLLIN, 0};
      const int ready = ::poll(&fd, 1, wait_ms);
      if (ready < 0 && errno == EINTR) continue;
      if (ready == 0) return false;  // timed out
      char chunk[4096];
      const ssize_t n = ::read(out_, chunk, sizeof(chunk));
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) {
        CloseOut();
        // A last line without a newline still counts.
        if (buffer_.empty()) return false;
        line->swap(buffer_);
        buffer_.clear();
        return true;
      }
      buffer_.append(chunk, static_cast<size_t>(n));
    }
  }

  // Everything left on stdout, up to EOF.
  std::string ReadAll() {
    std::string all, line;
    while (ReadLine(&line)) all += line + "\n";
    return all;
  }

  // Sends `signal`; SIGKILL also reaps the child.
  void Kill(int signal) {
    if (pid_ <= 0) return;
    ::kill(pid_, signal);
    if (signal == SIGKILL) Wait();
  }

  // Waits for the exit; returns the exit status (128 + signal when killed).
  int Wait() {
    if (pid_ <= 0) return exit_code_;
    int status = 0;
    while (::waitpid(pid_, &status, 0) < 0 && errno == EINTR) {
    }
    pid_ = -1;
    CloseOut();
    exit_code_ = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    return exit_code_;
  }

  pid_t pid() const { return pid_; }

 private:
  void CloseOut() {
    if (out_ >= 0) ::close(out_);
    out_ = -1;
  }

  pid_t pid_ = -1;
  int out_ = -1;
  std::string buffer_;
  int exit_code_ = -1;
};

}  // namespace rgbd::subprocess

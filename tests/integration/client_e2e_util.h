// Helpers for the client's and the end-to-end integration tests: the real rgbd-server,
// rgbd-worker and rgbd binaries as subprocesses on loopback (port 0, the `listening grpc=...
// http=...` line parsed from stdout), tokens from `rgbd-server token create`, temp folders.
#pragma once

#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "tests/integration/subprocess.h"

namespace rgbd::e2e {

inline std::string SourceDir() {
  const char* env = std::getenv("RGBD_SOURCE_DIR");
  return env ? env : std::filesystem::current_path().string();
}
inline std::string BinaryDir() {
  const char* env = std::getenv("RGBD_BINARY_DIR");
  return env ? env : (std::filesystem::current_path() / "build").string();
}
inline std::string Bin(const std::string& name) { return BinaryDir() + "/bin/" + name; }
inline std::string TumDir() { return SourceDir() + "/../shared/data/tum/rgbd_dataset_freiburg1_rpy"; }

inline std::filesystem::path FreshDir(const std::string& name) {
  auto dir = std::filesystem::temp_directory_path() / ("rgbd_e2e_" + name + "_" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

using subprocess::Process;

// Runs a command to completion; returns its exit code and stdout.
struct RunResult {
  int code = -1;
  std::string out;
};
inline RunResult RunProgram(const std::vector<std::string>& argv, const std::string& stderr_path = "/dev/null") {
  Process process;
  RunResult result;
  if (!process.Start(argv, stderr_path)) return result;
  result.out = process.ReadAll();
  result.code = process.Wait();
  return result;
}

inline std::string Trim(std::string s) {
  while (!s.empty() && (s.back() == '\n' || s.back() == ' ')) s.pop_back();
  return s;
}

// The real rgbd-server on loopback with a data folder that outlives restarts.
class ServerProcess {
 public:
  explicit ServerProcess(std::filesystem::path data) : data_(std::move(data)) {}

  std::string Token(const std::string& name, const std::string& role) {
    RunResult r =
        RunProgram({Bin("rgbd-server"), "token", "create", "--data", data_.string(), "--name", name, "--role", role},
                   (data_ / "token.log").string());
    EXPECT_EQ(r.code, 0) << "token create failed";
    return Trim(r.out);
  }

  // Starts the server; `grpc_port` 0 picks a free one. Extra flags, e.g. {"--workers", "0"}.
  bool Start(const std::vector<std::string>& extra, int grpc_port = 0) {
    std::vector<std::string> argv = {
        Bin("rgbd-server"), "--data",     data_.string(), "--listen", "127.0.0.1:" + std::to_string(grpc_port),
        "--http",           "127.0.0.1:0"};
    argv.insert(argv.end(), extra.begin(), extra.end());
    process_ = std::make_unique<Process>();
    if (!process_->Start(argv, (data_ / "server.log").string())) return false;
    std::string line;
    while (process_->ReadLine(&line)) {
      const size_t grpc = line.find("listening grpc=");
      if (grpc == std::string::npos) continue;
      std::istringstream in(line.substr(grpc + 15));
      in >> grpc_;
      const size_t http = line.find("http=");
      if (http != std::string::npos) http_ = line.substr(http + 5);
      // The server logs to stderr; what little more it prints on stdout fits the pipe's buffer.
      return true;
    }
    return false;
  }
  void Kill(int signal = SIGKILL) {
    if (!process_) return;
    process_->Kill(signal);
    if (signal != SIGKILL) process_->Wait();
    process_.reset();
  }
  ~ServerProcess() { Kill(SIGKILL); }

  const std::string& grpc() const { return grpc_; }
  int grpc_port() const { return std::stoi(grpc_.substr(grpc_.rfind(':') + 1)); }
  const std::filesystem::path& data() const { return data_; }
  std::string Log() const {
    std::ifstream in(data_ / "server.log");
    return std::string(std::istreambuf_iterator<char>(in), {});
  }

 private:
  std::filesystem::path data_;
  std::unique_ptr<Process> process_;
  std::string grpc_;
  std::string http_;
};

}  // namespace rgbd::e2e

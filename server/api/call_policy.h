// What every gRPC call of the server gets, whatever its service (a server interceptor, so the
// handlers in services.cc stay as they are):
//   - a server-side deadline (issue 11): a call may take at most max_unary_call_ms (unary) or
//     max_stream_call_ms (any streaming call); a client deadline that is shorter stays in force,
//     a longer one or none is cut to the maximum. At the maximum the call is cancelled with
//     DEADLINE_EXCEEDED ("server deadline of N ms exceeded"), exactly what the client sees when
//     its own deadline passes; handlers that wait (WatchJob, FetchFrames follow, StreamFrames)
//     notice the cancellation within their polling period and return.
//   - the /metrics counters (metrics.h): rgbd_errors_total{code} for every call that ends with a
//     status other than OK, rgbd_active_streams for the StreamFrames calls in progress.
// One watchdog thread sleeps until the earliest server deadline; it only touches calls still
// registered, and a call leaves the registry (under the same mutex) when its handler sends the
// status, so no call is used after it ended.
#pragma once

#include <grpcpp/support/server_interceptor.h>

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <thread>

namespace rgbd::server {

struct CallLimits {
  int64_t max_unary_call_ms = 60'000;          // 0 = no server-side maximum
  int64_t max_stream_call_ms = 6 * 3'600'000;  // 6 h: a long capture, a long job's WatchJob
  bool Check(std::string* why) const;
};

class CallPolicy {
 public:
  explicit CallPolicy(CallLimits limits);
  ~CallPolicy();
  CallPolicy(const CallPolicy&) = delete;
  CallPolicy& operator=(const CallPolicy&) = delete;

  // For ServerBuilder::experimental().SetInterceptorCreators; `this` must outlive the server.
  std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface> NewFactory();

  // The server-side maximum of a call of that type, ms (0: none).
  int64_t MaxMs(grpc::experimental::ServerRpcInfo::Type type) const;

  // Registry of the calls with a server deadline (used by the interceptor).
  using Clock = std::chrono::steady_clock;
  void Register(grpc::ServerContextBase* context, Clock::time_point deadline, int64_t max_ms);
  // Removes the call; true when the watchdog had already cancelled it.
  bool Unregister(grpc::ServerContextBase* context);

 private:
  struct Entry {
    Clock::time_point deadline;
    int64_t max_ms = 0;
    bool fired = false;
  };
  void Loop();

  const CallLimits limits_;
  std::mutex mutex_;
  std::condition_variable cv_;
  bool stop_ = false;
  std::map<grpc::ServerContextBase*, Entry> calls_;  // guarded by mutex_
  std::thread thread_;
};

}  // namespace rgbd::server

#include "server/api/call_policy.h"

#include <grpc/grpc.h>
#include <grpcpp/server_context.h>

#include <cstring>
#include <string>

#include "absl/strings/str_cat.h"
#include "server/api/metrics.h"

namespace rgbd::server {
namespace {

using grpc::experimental::InterceptionHookPoints;

constexpr char kStreamFrames[] = "/rgbd.v1.Capture/StreamFrames";

class CallInterceptor : public grpc::experimental::Interceptor {
 public:
  CallInterceptor(CallPolicy* policy, grpc::experimental::ServerRpcInfo* info) : policy_(*policy), info_(*info) {}
  ~CallInterceptor() override {
    // Normally gone at PRE_SEND_STATUS already; this covers a call that never sent one.
    if (registered_) policy_.Unregister(info_.server_context());
    if (streaming_frames_) GlobalServerCounters().active_streams.fetch_sub(1);
  }

  void Intercept(grpc::experimental::InterceptorBatchMethods* methods) override {
    if (methods->QueryInterceptionHookPoint(InterceptionHookPoints::POST_RECV_INITIAL_METADATA)) {
      Start();
    }
    if (methods->QueryInterceptionHookPoint(InterceptionHookPoints::PRE_SEND_STATUS)) {
      Finish(methods->GetSendStatus());
    }
    methods->Proceed();
  }

 private:
  void Start() {
    if (started_) return;
    started_ = true;
    if (std::strcmp(info_.method(), kStreamFrames) == 0) {
      streaming_frames_ = true;
      GlobalServerCounters().active_streams.fetch_add(1);
    }
    const int64_t max_ms = policy_.MaxMs(info_.type());
    if (max_ms <= 0) return;
    // The client's own deadline is enforced by gRPC; the server's only matters when it is earlier.
    const auto client_left = info_.server_context()->deadline() - std::chrono::system_clock::now();
    if (client_left <= std::chrono::milliseconds(max_ms)) return;
    policy_.Register(info_.server_context(), CallPolicy::Clock::now() + std::chrono::milliseconds(max_ms), max_ms);
    registered_ = true;
  }

  void Finish(const grpc::Status& status) {
    bool fired = false;
    if (registered_) {
      fired = policy_.Unregister(info_.server_context());
      registered_ = false;
    }
    if (streaming_frames_) {
      GlobalServerCounters().active_streams.fetch_sub(1);
      streaming_frames_ = false;
    }
    // A call the watchdog ended was counted as DEADLINE_EXCEEDED there.
    if (!fired && !status.ok()) {
      GlobalServerCounters().CountError(static_cast<absl::StatusCode>(status.error_code()));
    }
  }

  CallPolicy& policy_;
  grpc::experimental::ServerRpcInfo& info_;
  bool started_ = false;
  bool registered_ = false;
  bool streaming_frames_ = false;
};

class CallInterceptorFactory : public grpc::experimental::ServerInterceptorFactoryInterface {
 public:
  explicit CallInterceptorFactory(CallPolicy* policy) : policy_(policy) {}
  grpc::experimental::Interceptor* CreateServerInterceptor(grpc::experimental::ServerRpcInfo* info) override {
    return new CallInterceptor(policy_, info);
  }

 private:
  CallPolicy* policy_;
};

}  // namespace

bool CallLimits::Check(std::string* why) const {
  if (max_unary_call_ms < 0 || max_stream_call_ms < 0) {
    *why = "max_unary_call_ms and max_stream_call_ms must be >= 0 (0 = no maximum)";
    return false;
  }
  return true;
}

CallPolicy::CallPolicy(CallLimits limits) : limits_(limits) {
  if (limits_.max_unary_call_ms > 0 || limits_.max_stream_call_ms > 0) {
    thread_ = std::thread([this] { Loop(); });
  }
}

CallPolicy::~CallPolicy() {
  {
    std::lock_guard lock(mutex_);
    stop_ = true;
  }
  cv_.notify_all();
  if (thread_.joinable()) thread_.join();
}

std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface> CallPolicy::NewFactory() {
  return std::make_unique<CallInterceptorFactory>(this);
}

int64_t CallPolicy::MaxMs(grpc::experimental::ServerRpcInfo::Type type) const {
  return type == grpc::experimental::ServerRpcInfo::Type::UNARY ? limits_.max_unary_call_ms
                                                                : limits_.max_stream_call_ms;
}

void CallPolicy::Register(grpc::ServerContextBase* context, Clock::time_point deadline, int64_t max_ms) {
  {
    std::lock_guard lock(mutex_);
    calls_[context] = Entry{deadline, max_ms, false};
  }
  cv_.notify_all();
}

bool CallPolicy::Unregister(grpc::ServerContextBase* context) {
  std::lock_guard lock(mutex_);
  auto it = calls_.find(context);
  if (it == calls_.end()) return false;
  const bool fired = it->second.fired;
  calls_.erase(it);
  return fired;
}

void CallPolicy::Loop() {
  std::unique_lock lock(mutex_);
  while (!stop_) {
    const auto now = Clock::now();
    auto next = now + std::chrono::seconds(60);
    for (auto& [context, entry] : calls_) {
      if (entry.fired) continue;
      if (entry.deadline <= now) {
        // Cancelled with the status the client gets, not the CANCELLED of TryCancel(); the call
        // is still registered, so its grpc_call is alive (it leaves under this mutex).
        entry.fired = true;
        const std::string message = absl::StrCat("server deadline of ", entry.max_ms, " ms exceeded");
        grpc_call_cancel_with_status(context->c_call(), GRPC_STATUS_DEADLINE_EXCEEDED, message.c_str(), nullptr);
        GlobalServerCounters().CountError(absl::StatusCode::kDeadlineExceeded);
      } else {
        next = std::min(next, entry.deadline);
      }
    }
    cv_.wait_until(lock, next);
  }
}

}  // namespace rgbd::server

#include "server/api/http_gateway.h"

#include <httplib.h>
#include <sys/socket.h>

#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "server/api/convert.h"
#include "server/api/metrics.h"
#include "server/api/viewer.h"

namespace rgbd::server {
namespace {

int HttpStatus(absl::StatusCode code) {
  switch (code) {
    case absl::StatusCode::kOk: return 200;
    case absl::StatusCode::kUnauthenticated: return 401;
    case absl::StatusCode::kPermissionDenied: return 403;
    case absl::StatusCode::kNotFound: return 404;
    case absl::StatusCode::kInvalidArgument: return 400;
    case absl::StatusCode::kOutOfRange: return 416;
    case absl::StatusCode::kResourceExhausted: return 429;
    case absl::StatusCode::kUnavailable: return 503;
    default: return 500;
  }
}

void Error(httplib::Response& res, const absl::Status& status) {
  GlobalServerCounters().CountError(status.code());  // GET /metrics rgbd_errors_total{code}
  res.status = HttpStatus(status.code());
  if (res.status == 401) res.set_header("WWW-Authenticate", "Bearer");
  nlohmann::json j = {{"error", std::string(status.message())},
                      {"code", absl::StatusCodeToString(status.code())}};
  res.set_content(j.dump(), "application/json");
}

absl::StatusOr<Principal> HttpCaller(const ServiceDeps& deps, const httplib::Request& req) {
  auto p = deps.auth->Authenticate(req.get_header_value("Authorization"));
  if (!p.ok()) return p.status();
  absl::Status role = RequireRole(*p, {Role::kClient, Role::kAdmin});
  if (!role.ok()) return role;
  return p;
}

absl::StatusOr<JobRecord> HttpJob(const ServiceDeps& deps, const Principal& who,
                                  const std::string& id) {
  auto j = deps.queue->Get(id);
  if (!j.ok()) return j.status();
  if (!j->has_value() || !who.CanSee((*j)->owner)) {
    return absl::NotFoundError(absl::StrCat("no job ", id));
  }
  return **j;
}

std::optional<JobState> ParseState(const std::string& s) {
  for (JobState st : {JobState::kQueued, JobState::kRunning, JobState::kSucceeded,
                      JobState::kFailed, JobState::kCanceled}) {
    if (s == JobStateName(st)) return st;
  }
  return std::nullopt;
}

constexpr size_t kHttpThreads = 128;  // concurrent HTTP connections served at once
constexpr int kHttpBacklog = 512;     // pending connects the kernel queues

}  // namespace

HttpGateway::HttpGateway(ServiceDeps deps) : deps_(deps) {}

HttpGateway::~HttpGateway() { Stop(); }

absl::StatusOr<int> HttpGateway::Start(const std::string& host, int port,
                                       const std::string& tls_cert, const std::string& tls_key) {
  if (!tls_cert.empty()) {
    server_ = std::make_unique<httplib::SSLServer>(tls_cert.c_str(), tls_key.c_str());
  } else {
    server_ = std::make_unique<httplib::Server>();
  }
  if (!server_->is_valid()) return absl::InvalidArgumentError("cannot set up the HTTP server (TLS files?)");
  // httplib serves each keep-alive connection on one pool thread until it goes idle, so its
  // default pool (max(8, cores - 1) threads) stalls the 9th concurrent poller for the keep-alive
  // timeout (measured: p99 ~1 s with 64 pollers). Threads waiting on an idle socket cost no CPU.
  server_->new_task_queue = [] { return new httplib::ThreadPool(kHttpThreads); };
  server_->set_keep_alive_timeout(2);
  // Responses are written as headers then body: without TCP_NODELAY the body waits for the
  // client's delayed ACK (~40 ms per request on loopback, measured).
  server_->set_tcp_nodelay(true);
  // httplib listens with a backlog of 5, so a burst of connects overflows it and the SYNs are
  // retried after 1 s; remember the socket and listen again with a deeper backlog after bind.
  server_->set_socket_options([this](int sock) {
    httplib::default_socket_options(sock);
    listen_socket_ = sock;
  });
  Routes();
  int bound = port == 0 ? server_->bind_to_any_port(host) : (server_->bind_to_port(host, port) ? port : -1);
  if (bound <= 0) return absl::UnavailableError(absl::StrCat("cannot bind HTTP ", host, ":", port));
  if (listen_socket_ >= 0) (void)::listen(listen_socket_, kHttpBacklog);
  thread_ = std::thread([this] { server_->listen_after_bind(); });
  return bound;
}

void HttpGateway::Stop() {
  if (server_) server_->stop();
  if (thread_.joinable()) thread_.join();
}

void HttpGateway::Routes() {
  server_->Get("/healthz", [](const httplib::Request&, httplib::Response& res) {
    res.set_content("ok\n", "text/plain");
  });
  // GET /metrics (Prometheus text, no token), /readyz and the browser viewer (viewer.h).
  RegisterMetricsRoute(*server_, deps_.queue);
  RegisterReadyRoute(*server_, deps_.queue, deps_.draining, deps_.blobs);
  RegisterViewerRoutes(*server_);

  server_->Get("/v1/jobs", [this](const httplib::Request& req, httplib::Response& res) {
    auto who = HttpCaller(deps_, req);
    if (!who.ok()) return Error(res, who.status());
    std::optional<JobState> state;
    if (req.has_param("state")) {
      state = ParseState(req.get_param_value("state"));
      if (!state) return Error(res, absl::InvalidArgumentError("bad state"));
    }
    int limit = 100;
    if (req.has_param("limit") && !absl::SimpleAtoi(req.get_param_value("limit"), &limit)) {
      return Error(res, absl::InvalidArgumentError("bad limit"));
    }
    limit = limit <= 0 ? 100 : std::min(limit, 1000);
    auto jobs = deps_.queue->List(who->owner_filter(), state, limit);
    if (!jobs.ok()) return Error(res, jobs.status());
    std::string body = "{\"jobs\": [";
    for (size_t i = 0; i < jobs->size(); ++i) {
      if (i) body += ", ";
      const auto live = deps_.ingestor->live().Progress((*jobs)[i].id);
      body += JobJson((*jobs)[i], live ? &*live : nullptr);
    }
    body += "]}";
    res.set_content(body, "application/json");
  });

  server_->Get(R"(/v1/jobs/([A-Za-z0-9_-]+))",
               [this](const httplib::Request& req, httplib::Response& res) {
                 auto who = HttpCaller(deps_, req);
                 if (!who.ok()) return Error(res, who.status());
                 auto job = HttpJob(deps_, *who, req.matches[1]);
                 if (!job.ok()) return Error(res, job.status());
                 const auto live = deps_.ingestor->live().Progress(job->id);
                 res.set_content(JobJson(*job, live ? &*live : nullptr), "application/json");
               });

  server_->Get(R"(/v1/jobs/([A-Za-z0-9_-]+)/artifacts)",
               [this](const httplib::Request& req, httplib::Response& res) {
                 auto who = HttpCaller(deps_, req);
                 if (!who.ok()) return Error(res, who.status());
                 auto job = HttpJob(deps_, *who, req.matches[1]);
                 if (!job.ok()) return Error(res, job.status());
                 auto list = deps_.store->ListArtifacts(job->id);
                 if (!list.ok()) return Error(res, list.status());
                 nlohmann::json arr = nlohmann::json::array();
                 for (const auto& a : *list) {
                   arr.push_back({{"name", a.name},
                                  {"size", a.size},
                                  {"xxh64", absl::StrFormat("%016x", a.xxh64)},
                                  {"content_type", a.content_type}});
                 }
                 res.set_content(nlohmann::json{{"artifacts", arr}}.dump(), "application/json");
               });

  server_->Get(
      R"(/v1/jobs/([A-Za-z0-9_-]+)/artifacts/([A-Za-z0-9._-]+))",
      [this](const httplib::Request& req, httplib::Response& res) {
        auto who = HttpCaller(deps_, req);
        if (!who.ok()) return Error(res, who.status());
        auto job = HttpJob(deps_, *who, req.matches[1]);
        if (!job.ok()) return Error(res, job.status());
        auto artifact = deps_.store->GetArtifact(job->id, req.matches[2]);
        if (!artifact.ok()) return Error(res, artifact.status());
        if (!artifact->has_value()) {
          return Error(res, absl::NotFoundError(absl::StrCat("no artifact ", std::string(req.matches[2]))));
        }
        const ArtifactRecord a = **artifact;
        std::string etag = absl::StrFormat("\"%016x\"", a.xxh64);
        res.set_header("ETag", etag);
        res.set_header("Accept-Ranges", "bytes");
        if (req.get_header_value("If-None-Match") == etag) {
          res.status = 304;
          return;
        }
        // Ranges are served by httplib from the content provider (206 / 416 / multipart).
        BlobStore* blobs = deps_.blobs;
        std::string key = a.blob;
        res.set_content_provider(
            static_cast<size_t>(a.size), a.content_type,
            [blobs, key](size_t offset, size_t length, httplib::DataSink& sink) {
              size_t n = std::min<size_t>(length, 1 << 20);
              auto data = blobs->Read(key, static_cast<int64_t>(offset), static_cast<int64_t>(n));
              if (!data.ok() || data->empty()) return false;
              return sink.write(data->data(), data->size());
            });
      });
}

}  // namespace rgbd::server

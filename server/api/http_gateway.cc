#include "server/api/http_gateway.h"

#include <spdlog/spdlog.h>

#include <nlohmann/json.hpp>
#include <random>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "server/api/convert.h"
#include "server/api/lifecycle.h"
#include "server/api/metrics.h"
#include "server/api/viewer.h"

namespace rgbd::server {
namespace {

using http::HttpRequest;
using http::HttpResponse;

int HttpStatus(absl::StatusCode code) {
  switch (code) {
    case absl::StatusCode::kOk:
      return 200;
    case absl::StatusCode::kUnauthenticated:
      return 401;
    case absl::StatusCode::kPermissionDenied:
      return 403;
    case absl::StatusCode::kNotFound:
      return 404;
    case absl::StatusCode::kInvalidArgument:
      return 400;
    case absl::StatusCode::kOutOfRange:
      return 416;
    case absl::StatusCode::kResourceExhausted:
      return 429;
    case absl::StatusCode::kFailedPrecondition:
      return 409;
    case absl::StatusCode::kUnavailable:
      return 503;
    default:
      return 500;
  }
}

void Error(HttpResponse& res, const absl::Status& status) {
  GlobalServerCounters().CountError(status.code());  // GET /metrics rgbd_errors_total{code}
  http::SetJsonError(res, HttpStatus(status.code()), absl::StatusCodeToString(status.code()),
                     std::string(status.message()));
  if (res.status == 401) res.SetHeader("WWW-Authenticate", "Bearer");
}

absl::StatusOr<Principal> HttpCaller(const ServiceDeps& deps, const HttpRequest& req) {
  auto p = deps.auth->Authenticate(req.Header("Authorization"));
  if (!p.ok()) return p.status();
  absl::Status role = RequireRole(*p, {Role::kClient, Role::kAdmin});
  if (!role.ok()) return role;
  return p;
}

absl::StatusOr<JobRecord> HttpJob(const ServiceDeps& deps, const Principal& who, const std::string& id) {
  auto j = deps.queue->Get(id);
  if (!j.ok()) return j.status();
  if (!j->has_value() || !who.CanSee((*j)->owner)) {
    return absl::NotFoundError(absl::StrCat("no job ", id));
  }
  return **j;
}

std::optional<JobState> ParseState(const std::string& s) {
  for (JobState st :
       {JobState::kQueued, JobState::kRunning, JobState::kSucceeded, JobState::kFailed, JobState::kCanceled}) {
    if (s == JobStateName(st)) return st;
  }
  return std::nullopt;
}

// Whether an entity-tag list (If-None-Match) names `etag`: "*" or one of its tags, compared
// weakly (RFC 9110 §13.1.2: a W/ prefix does not matter for If-None-Match).
bool EtagListMatches(const std::string& list, const std::string& etag) {
  size_t begin = 0;
  while (begin <= list.size()) {
    size_t end = list.find(',', begin);
    if (end == std::string::npos) end = list.size();
    std::string_view tag(list.data() + begin, end - begin);
    while (!tag.empty() && (tag.front() == ' ' || tag.front() == '\t')) tag.remove_prefix(1);
    while (!tag.empty() && (tag.back() == ' ' || tag.back() == '\t')) tag.remove_suffix(1);
    if (tag == "*") return true;
    if (tag.substr(0, 2) == "W/") tag.remove_prefix(2);
    if (tag == etag) return true;
    begin = end + 1;
  }
  return false;
}

// A multipart boundary that cannot be predicted from the request (so a stored artifact cannot
// be made to contain it on purpose).
std::string RandomBoundary() {
  thread_local std::mt19937_64 random{std::random_device{}()};
  return absl::StrFormat("rgbd-%016x%016x", random(), random());
}

// The artifact's bytes for GET/HEAD with Range handling (RFC 9110 §14): the selection decides
// 200 (whole), 206 (one range, or multipart/byteranges for 2..max_ranges), or 416.
void ServeArtifact(const HttpRequest& req, const ArtifactRecord& a, BlobStore* blobs,
                   const http::ByteRangeOptions& options, HttpResponse& res) {
  const std::string etag = absl::StrFormat("\"%016x\"", a.xxh64);
  res.SetHeader("ETag", etag);
  res.SetHeader("Accept-Ranges", "bytes");
  if (req.HasHeader("If-None-Match") && EtagListMatches(req.Header("If-None-Match"), etag)) {
    res.status = 304;
    return;
  }
  const int64_t size = a.size;
  http::ByteRangeSelection selection;
  // Range is defined for GET only; If-Range with another validator asks for the whole new
  // representation (§13.1.5; the strong comparison: our tags are strong).
  const bool if_range_holds = !req.HasHeader("If-Range") || req.Header("If-Range") == etag;
  if (req.method == "GET" && req.HasHeader("Range") && if_range_holds) {
    selection = http::ParseByteRanges(req.Header("Range"), size, options);
  }
  if (selection.outcome == http::RangeOutcome::kUnsatisfiable) {
    Error(res, absl::OutOfRangeError(absl::StrCat("range not satisfiable: ", req.Header("Range"))));
    res.SetHeader("Content-Range", http::UnsatisfiedRangeValue(size));
    return;
  }
  const std::string key = a.blob;
  res.source = [blobs, key](int64_t offset, int64_t length) { return blobs->Read(key, offset, length); };
  if (selection.outcome == http::RangeOutcome::kIgnore) {
    res.SetHeader("Content-Type", a.content_type);
    res.slices = {{"", 0, size}};
    return;
  }
  res.status = 206;
  if (selection.ranges.size() == 1) {
    const http::ByteRange& range = selection.ranges[0];
    res.SetHeader("Content-Type", a.content_type);
    res.SetHeader("Content-Range", http::ContentRangeValue(range, size));
    res.slices = {{"", range.first, range.length()}};
    return;
  }
  const http::MultipartLayout layout =
      http::MultipartByteranges(selection.ranges, size, a.content_type, RandomBoundary());
  res.SetHeader("Content-Type", layout.content_type);
  for (const http::MultipartPart& part : layout.parts) {
    res.slices.push_back({part.prefix, part.range.first, part.range.length()});
  }
  res.slices.push_back({layout.trailer, 0, 0});
}

}  // namespace

HttpGateway::HttpGateway(ServiceDeps deps, HttpGatewayOptions options) : deps_(deps), options_(options) {}

HttpGateway::~HttpGateway() { Stop(); }

absl::StatusOr<int> HttpGateway::Start(const std::string& host, int port, const std::string& tls_cert,
                                       const std::string& tls_key) {
  std::string why;
  if (!options_.Check(&why)) return absl::InvalidArgumentError(why);
  Routes();
  // Refusals the server gives itself (caps, oversized or malformed requests) are counted like
  // the handlers' errors (rgbd_errors_total{code}).
  server_ = std::make_unique<http::HttpServer>(&router_, options_.limits,
                                               [](absl::StatusCode code) { GlobalServerCounters().CountError(code); });
  return server_->Start(host, port, tls_cert, tls_key);
}

void HttpGateway::Stop() {
  if (server_) server_->Stop();
}

http::HttpServerStats HttpGateway::stats() const { return server_ ? server_->stats() : http::HttpServerStats{}; }

void HttpGateway::Routes() {
  router_.SetFallback([](const HttpRequest& req, const std::vector<std::string>& allowed, HttpResponse& res) {
    if (allowed.empty()) return Error(res, absl::NotFoundError(absl::StrCat("no route for ", req.path)));
    Error(res, absl::UnimplementedError(absl::StrCat(req.method, " is not allowed on ", req.path)));
    res.status = 405;
    std::string allow;
    for (const std::string& method : allowed) {
      absl::StrAppend(&allow, allow.empty() ? "" : ", ", method, method == "GET" ? ", HEAD" : "");
    }
    res.SetHeader("Allow", allow);
  });
  router_.Get("/healthz", [](const HttpRequest&, HttpResponse& res) { res.SetContent("ok\n", "text/plain"); });
  // GET /metrics (Prometheus text, no token), /readyz and the browser viewer (viewer.h).
  RegisterMetricsRoute(router_, deps_.queue);
  RegisterReadyRoute(router_, deps_.queue, deps_.draining, deps_.blobs);
  RegisterViewerRoutes(router_);

  router_.Get("/v1/jobs", [this](const HttpRequest& req, HttpResponse& res) {
    auto who = HttpCaller(deps_, req);
    if (!who.ok()) return Error(res, who.status());
    std::optional<JobState> state;
    if (auto text = req.Query("state")) {
      state = ParseState(*text);
      if (!state) return Error(res, absl::InvalidArgumentError("bad state"));
    }
    int limit = 100;
    if (auto text = req.Query("limit"); text && !absl::SimpleAtoi(*text, &limit)) {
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
    res.SetContent(body, "application/json");
  });

  router_.Get(R"(/v1/jobs/([A-Za-z0-9_-]+))", [this](const HttpRequest& req, HttpResponse& res) {
    auto who = HttpCaller(deps_, req);
    if (!who.ok()) return Error(res, who.status());
    auto job = HttpJob(deps_, *who, req.matches[1]);
    if (!job.ok()) return Error(res, job.status());
    const auto live = deps_.ingestor->live().Progress(job->id);
    res.SetContent(JobJson(*job, live ? &*live : nullptr), "application/json");
  });

  // DELETE /v1/jobs/{id} and /v1/sessions/{id}: the same deletion as the gRPC DeleteJob /
  // DeleteSession (server/api/lifecycle.h), with the same ownership rules and codes.
  auto deleted_json = [](const Deletion& deletion) {
    return nlohmann::json{{"session", deletion.data.session_id}, {"job", deletion.data.job_id},
                          {"frames", deletion.data.frames},      {"bytes", deletion.data.bytes},
                          {"artifacts", deletion.data.artifacts}, {"canceled", deletion.canceled},
                          {"blobs_pending", deletion.blobs_pending}}
        .dump();
  };
  router_.Add("DELETE", R"(/v1/jobs/([A-Za-z0-9_-]+))", [this, deleted_json](const HttpRequest& req, HttpResponse& res) {
    auto who = deps_.auth->Authenticate(req.Header("Authorization"));
    if (!who.ok()) return Error(res, who.status());
    auto deleted = DeleteJob(deps_, *who, req.matches[1]);
    if (!deleted.ok()) return Error(res, deleted.status());
    res.SetContent(deleted_json(*deleted), "application/json");
  });
  router_.Add("DELETE", R"(/v1/sessions/([A-Za-z0-9_-]+))",
              [this, deleted_json](const HttpRequest& req, HttpResponse& res) {
                auto who = deps_.auth->Authenticate(req.Header("Authorization"));
                if (!who.ok()) return Error(res, who.status());
                auto deleted = DeleteSession(deps_, *who, req.matches[1]);
                if (!deleted.ok()) return Error(res, deleted.status());
                res.SetContent(deleted_json(*deleted), "application/json");
              });

  router_.Get(R"(/v1/jobs/([A-Za-z0-9_-]+)/artifacts)", [this](const HttpRequest& req, HttpResponse& res) {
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
    res.SetContent(nlohmann::json{{"artifacts", arr}}.dump(), "application/json");
  });

  router_.Get(R"(/v1/jobs/([A-Za-z0-9_-]+)/artifacts/([A-Za-z0-9._-]+))",
              [this](const HttpRequest& req, HttpResponse& res) {
                auto who = HttpCaller(deps_, req);
                if (!who.ok()) return Error(res, who.status());
                auto job = HttpJob(deps_, *who, req.matches[1]);
                if (!job.ok()) return Error(res, job.status());
                auto artifact = deps_.store->GetArtifact(job->id, req.matches[2]);
                if (!artifact.ok()) return Error(res, artifact.status());
                if (!artifact->has_value()) {
                  return Error(res, absl::NotFoundError(absl::StrCat("no artifact ", req.matches[2])));
                }
                ServeArtifact(req, **artifact, deps_.blobs, options_.ranges, res);
              });
}

}  // namespace rgbd::server

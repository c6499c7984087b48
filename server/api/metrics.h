// GET /metrics: the server's state in the Prometheus text exposition format
// (version 0.0.4), written here (prometheus-cpp is not in Debian 12). No token
// needed, like /healthz: the numbers are aggregates, never ids, names or
// owners.
//
// Families (all names prefixed rgbd_):
//   rgbd_jobs{state}                       gauge      jobs in the queue by
//   state (queued, running,
//                                                     succeeded, failed,
//                                                     canceled)
//   rgbd_job_duration_seconds{state}       histogram  first lease -> finish, of
//   finished jobs rgbd_job_stage_duration_seconds{stage} histogram  time in
//   each pipeline stage, finished jobs rgbd_workers gauge      local worker
//   processes configured (set by
//                                                     server/main.cc)
//   rgbd_upload_frames_total               counter    frames stored by
//   StreamFrames rgbd_upload_bytes_total                counter    payload
//   bytes of those frames rgbd_active_streams                    gauge
//   StreamFrames calls in progress rgbd_errors_total{code} counter    RPCs and
//   HTTP requests that failed, by
//                                                     absl/gRPC status code
//                                                     name
// The job families are computed at scrape time from the job queue (so they
// survive restarts and count every job in the database); the
// upload/stream/error families come from ServerCounters, which the services
// increment (GlobalServerCounters()).
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "server/queue/job_queue.h"
#include "server/store/blob_store.h"

namespace rgbd::server::http {
class HttpRouter;
}

namespace rgbd::server {

struct MetricLabel {
  std::string name;
  std::string value;
};

// Builds one exposition: Family() once per metric family (its # HELP and # TYPE
// lines), then its samples. Label values are escaped (\\, \", \n); values print
// as integers when integral, as +Inf / -Inf / NaN when not finite, else with 17
// significant digits.
class PrometheusText {
 public:
  // type: "counter", "gauge" or "histogram".
  void Family(const std::string& name, const std::string& type, const std::string& help);
  void Sample(const std::string& name, const std::vector<MetricLabel>& labels, double value);
  // A histogram's _bucket{le} (cumulative, ending with le="+Inf"), _sum and
  // _count samples of `observations` for the given increasing upper bounds.
  void Histogram(const std::string& name, const std::vector<MetricLabel>& labels,
                 const std::vector<double>& upper_bounds, const std::vector<double>& observations);
  const std::string& text() const { return text_; }

 private:
  std::string text_;
};

std::string FormatMetricValue(double value);

// Counters the services increment; all atomic, relaxed (monotone totals, read
// at scrape time).
struct ServerCounters {
  std::atomic<int64_t> upload_frames{0};
  std::atomic<int64_t> upload_bytes{0};
  std::atomic<int64_t> active_streams{0};
  std::atomic<int64_t> workers{0};
  std::array<std::atomic<int64_t>, 17> errors_by_code{};  // index: absl::StatusCode value

  void CountError(absl::StatusCode code);
};
// The process's counters (one server per process).
ServerCounters& GlobalServerCounters();

// Upper bounds (seconds) of the duration histograms: 0.1 s .. 1 h.
const std::vector<double>& DurationBuckets();

// The whole /metrics body.
absl::StatusOr<std::string> RenderMetrics(JobQueue& queue, const ServerCounters& counters);

// GET /readyz: 200 "ready" while the server is not draining (`draining` may be null), the
// database answers (a read through the job queue) and the blob store takes writes
// (BlobStore::CheckWritable(0): under its quota and free-space floor, a file can be created;
// `blobs` may be null), else 503 with the reason: the readiness probe of a load balancer or
// Kubernetes (GET /healthz, which only says the process serves HTTP, is the liveness probe).
void RegisterReadyRoute(http::HttpRouter& router, JobQueue* queue, const std::atomic<bool>* draining,
                        BlobStore* blobs = nullptr);

// Registers GET /metrics on the gateway's route table (text/plain; version=0.0.4).
// The counters are GlobalServerCounters().
void RegisterMetricsRoute(http::HttpRouter& router, JobQueue* queue);

}  // namespace rgbd::server

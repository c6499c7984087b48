#include "server/api/metrics.h"

#include <algorithm>
#include <cmath>
#include <map>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "server/http/http_server.h"

namespace rgbd::server {
namespace {

std::string EscapeLabelValue(const std::string& value) {
  std::string out;
  out.reserve(value.size());
  for (char c : value) {
    if (c == '\\') {
      out += "\\\\";
    } else if (c == '"') {
      out += "\\\"";
    } else if (c == '\n') {
      out += "\\n";
    } else {
      out += c;
    }
  }
  return out;
}

std::string EscapeHelp(const std::string& help) {
  std::string out;
  for (char c : help) {
    if (c == '\\') {
      out += "\\\\";
    } else if (c == '\n') {
      out += "\\n";
    } else {
      out += c;
    }
  }
  return out;
}

std::string LabelSet(const std::vector<MetricLabel>& labels) {
  if (labels.empty()) return "";
  std::string out = "{";
  for (size_t i = 0; i < labels.size(); ++i) {
    if (i > 0) out += ",";
    absl::StrAppend(&out, labels[i].name, "=\"", EscapeLabelValue(labels[i].value), "\"");
  }
  return out + "}";
}

// Jobs per List() call: the whole table in practice (a scrape every few seconds
// of a table of this size is cheap next to the pipeline's minutes per job).
constexpr int kMaxJobsScanned = 1'000'000;

}  // namespace

std::string FormatMetricValue(double value) {
  if (std::isnan(value)) return "NaN";
  if (std::isinf(value)) return value > 0 ? "+Inf" : "-Inf";
  if (value == std::floor(value) && std::abs(value) < 1e15) {
    return absl::StrCat(static_cast<int64_t>(value));
  }
  return absl::StrFormat("%.17g", value);
}

void PrometheusText::Family(const std::string& name, const std::string& type, const std::string& help) {
  absl::StrAppend(&text_, "# HELP ", name, " ", EscapeHelp(help), "\n# TYPE ", name, " ", type, "\n");
}

void PrometheusText::Sample(const std::string& name, const std::vector<MetricLabel>& labels, double value) {
  absl::StrAppend(&text_, name, LabelSet(labels), " ", FormatMetricValue(value), "\n");
}

void PrometheusText::Histogram(const std::string& name, const std::vector<MetricLabel>& labels,
                               const std::vector<double>& upper_bounds, const std::vector<double>& observations) {
  std::vector<double> sorted = observations;
  std::sort(sorted.begin(), sorted.end());
  double sum = 0;
  for (double v : sorted) sum += v;
  const std::string bucket = absl::StrCat(name, "_bucket");
  for (double bound : upper_bounds) {
    // Cumulative: observations <= bound (Prometheus's `le`).
    const auto count = std::upper_bound(sorted.begin(), sorted.end(), bound) - sorted.begin();
    std::vector<MetricLabel> with_le = labels;
    with_le.push_back({"le", FormatMetricValue(bound)});
    Sample(bucket, with_le, static_cast<double>(count));
  }
  std::vector<MetricLabel> with_inf = labels;
  with_inf.push_back({"le", "+Inf"});
  Sample(bucket, with_inf, static_cast<double>(sorted.size()));
  Sample(absl::StrCat(name, "_sum"), labels, sum);
  Sample(absl::StrCat(name, "_count"), labels, static_cast<double>(sorted.size()));
}

void ServerCounters::CountError(absl::StatusCode code) {
  const auto index = static_cast<size_t>(code);
  if (index < errors_by_code.size()) errors_by_code[index].fetch_add(1, std::memory_order_relaxed);
}

ServerCounters& GlobalServerCounters() {
  static ServerCounters* counters = new ServerCounters();
  return *counters;
}

const std::vector<double>& DurationBuckets() {
  static const std::vector<double> kBuckets = {0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30, 60, 120, 300, 600, 1200, 1800, 3600};
  return kBuckets;
}

absl::StatusOr<std::string> RenderMetrics(JobQueue& queue, const ServerCounters& counters) {
  PrometheusText out;
  constexpr JobState kStates[] = {JobState::kQueued, JobState::kRunning, JobState::kSucceeded, JobState::kFailed,
                                  JobState::kCanceled};
  std::map<JobState, std::vector<JobRecord>> by_state;
  for (JobState state : kStates) {
    auto jobs = queue.List(-1, state, kMaxJobsScanned);
    if (!jobs.ok()) return jobs.status();
    by_state[state] = *std::move(jobs);
  }
  out.Family("rgbd_jobs", "gauge", "Jobs in the queue by state.");
  for (JobState state : kStates) {
    out.Sample("rgbd_jobs", {{"state", JobStateName(state)}}, static_cast<double>(by_state[state].size()));
  }

  out.Family("rgbd_job_duration_seconds", "histogram",
             "Seconds from a job's first lease to its end, finished jobs by "
             "final state.");
  std::map<std::string, std::vector<double>> stage_seconds;
  for (JobState state : {JobState::kSucceeded, JobState::kFailed, JobState::kCanceled}) {
    std::vector<double> durations;
    for (const JobRecord& job : by_state[state]) {
      if (job.started_ms > 0 && job.finished_ms >= job.started_ms) {
        durations.push_back(static_cast<double>(job.finished_ms - job.started_ms) / 1000.0);
      }
      for (const StageRecord& stage : job.stages) stage_seconds[stage.name].push_back(stage.seconds);
    }
    out.Histogram("rgbd_job_duration_seconds", {{"state", JobStateName(state)}}, DurationBuckets(), durations);
  }
  out.Family("rgbd_job_stage_duration_seconds", "histogram",
             "Seconds spent in each pipeline stage, over finished jobs.");
  for (const auto& [stage, seconds] : stage_seconds) {
    out.Histogram("rgbd_job_stage_duration_seconds", {{"stage", stage}}, DurationBuckets(), seconds);
  }

  out.Family("rgbd_workers", "gauge", "Local worker processes the server was started with.");
  out.Sample("rgbd_workers", {}, static_cast<double>(counters.workers.load(std::memory_order_relaxed)));
  out.Family("rgbd_upload_frames_total", "counter", "Frames stored by StreamFrames.");
  out.Sample("rgbd_upload_frames_total", {},
             static_cast<double>(counters.upload_frames.load(std::memory_order_relaxed)));
  out.Family("rgbd_upload_bytes_total", "counter", "Colour and depth payload bytes of the stored frames.");
  out.Sample("rgbd_upload_bytes_total", {}, static_cast<double>(counters.upload_bytes.load(std::memory_order_relaxed)));
  out.Family("rgbd_active_streams", "gauge", "StreamFrames calls in progress.");
  out.Sample("rgbd_active_streams", {}, static_cast<double>(counters.active_streams.load(std::memory_order_relaxed)));
  out.Family("rgbd_errors_total", "counter", "Failed requests by status code.");
  for (size_t code = 1; code < counters.errors_by_code.size(); ++code) {
    out.Sample("rgbd_errors_total", {{"code", absl::StatusCodeToString(static_cast<absl::StatusCode>(code))}},
               static_cast<double>(counters.errors_by_code[code].load(std::memory_order_relaxed)));
  }
  return out.text();
}

void RegisterMetricsRoute(http::HttpRouter& router, JobQueue* queue) {
  router.Get("/metrics", [queue](const http::HttpRequest&, http::HttpResponse& res) {
    auto text = RenderMetrics(*queue, GlobalServerCounters());
    if (!text.ok()) {
      res.status = 503;
      res.SetContent(absl::StrCat("metrics unavailable: ", text.status().message(), "\n"), "text/plain");
      return;
    }
    res.SetContent(*text, "text/plain; version=0.0.4; charset=utf-8");
  });
}

void RegisterReadyRoute(http::HttpRouter& router, JobQueue* queue, const std::atomic<bool>* draining,
                        BlobStore* blobs) {
  router.Get("/readyz", [queue, draining, blobs](const http::HttpRequest&, http::HttpResponse& res) {
    if (draining != nullptr && draining->load()) {
      res.status = 503;
      res.SetContent("draining\n", "text/plain");
      return;
    }
    auto probe = queue->List(-1, JobState::kQueued, 1);
    if (!probe.ok()) {
      res.status = 503;
      res.SetContent(absl::StrCat("job queue unavailable: ", probe.status().message(), "\n"), "text/plain");
      return;
    }
    if (blobs != nullptr) {
      if (absl::Status writable = blobs->CheckWritable(0); !writable.ok()) {
        res.status = 503;
        res.SetContent(absl::StrCat("blob store not writable: ", writable.message(), "\n"), "text/plain");
        return;
      }
    }
    res.SetContent("ready\n", "text/plain");
  });
}

}  // namespace rgbd::server

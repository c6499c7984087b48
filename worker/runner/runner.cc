#include "worker/runner/runner.h"

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <unistd.h>
#include <xxhash.h>

#include <cmath>
#include <condition_variable>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <optional>
#include <sstream>
#include <thread>
#include <vector>

#include "common/codec/frame_codec.h"
#include "common/util/status_macros.h"
#include "rgbd/v1/rgbd.grpc.pb.h"
#include "worker/runner/session_source.h"

namespace rgbd::runner {
namespace fs = std::filesystem;
namespace {

using Clock = std::chrono::steady_clock;

double SecondsSince(Clock::time_point start) { return std::chrono::duration<double>(Clock::now() - start).count(); }

std::string DefaultWorkerId() {
  char host[256] = {0};
  if (::gethostname(host, sizeof(host) - 1) != 0) std::snprintf(host, sizeof(host), "worker");
  return fmt::format("{}-{}", host, ::getpid());
}

bool IsBadScan(absl::StatusCode code) {
  switch (code) {
    case absl::StatusCode::kInvalidArgument:
    case absl::StatusCode::kFailedPrecondition:
    case absl::StatusCode::kOutOfRange:
    case absl::StatusCode::kNotFound:
    case absl::StatusCode::kDataLoss:
    case absl::StatusCode::kUnimplemented:
      return true;
    default:
      return false;
  }
}

// Sends heartbeats with the latest progress from a background thread; learns of cancels and
// lost leases.
class Heartbeater {
 public:
  Heartbeater(const client::Connection& connection, v1::Worker::Stub& stub, const v1::LeaseJobResponse& lease,
              std::chrono::milliseconds period, std::chrono::milliseconds call_timeout)
      : connection_(connection),
        stub_(stub),
        job_id_(lease.job().job_id()),
        lease_id_(lease.lease_id()),
        call_timeout_(call_timeout) {
    SetPeriod(period, lease.lease_ms());
    configured_period_ = period;
    lease_ms_ = lease.lease_ms();
    last_ok_ = Clock::now();
    thread_ = std::thread([this] { Loop(); });
  }
  ~Heartbeater() { Stop(); }

  void Stop() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (stopped_) return;
      stopped_ = true;
    }
    cv_.notify_all();
    thread_.join();
  }

  // Records progress (called from the pipeline's thread(s)).
  void Update(const std::string& stage, double stage_fraction, double overall) {
    std::lock_guard<std::mutex> lock(mutex_);
    const auto now = Clock::now();
    if (stage != stage_) {
      if (!stages_.empty()) stages_.back().fraction = std::max(stages_.back().fraction, 1.0);
      bool known = false;
      for (const Stage& s : stages_) known |= s.name == stage;
      if (!known) stages_.push_back({stage, 0.0, now, now});
      stage_ = stage;
    }
    for (Stage& s : stages_) {
      if (s.name == stage) {
        s.fraction = std::clamp(stage_fraction, 0.0, 1.0);
        s.last = now;
      }
    }
    stage_fraction_ = std::clamp(stage_fraction, 0.0, 1.0);
    overall_ = std::max(overall_, std::clamp(overall, 0.0, 1.0));
  }

  // Live jobs: what each heartbeat reports as v1::LiveProgress (called on the heartbeat thread).
  void SetLive(std::function<v1::LiveProgress()> live) {
    std::lock_guard<std::mutex> lock(mutex_);
    live_ = std::move(live);
  }

  bool cancel() const { return cancel_.load(); }
  // False once the lease is known lost or canceled, or when no heartbeat got through for longer
  // than the lease (plus a grace second): the server has then expired it, or will at its next
  // look. While true, a transfer that fails with a transient error (the server restarting) is
  // worth retrying: the server keeps the lease in SQLite, so it outlives a restart.
  bool LeaseMayBeLive() {
    if (cancel_ || lease_lost_) return false;
    std::lock_guard<std::mutex> lock(mutex_);
    return lease_ms_ <= 0 || Clock::now() - last_ok_ < std::chrono::milliseconds(lease_ms_ + 1000);
  }
  bool lease_lost() const { return lease_lost_.load(); }
  int sent() const { return sent_.load(); }

 private:
  struct Stage {
    std::string name;
    double fraction = 0.0;
    Clock::time_point first;
    Clock::time_point last;
  };

  void SetPeriod(std::chrono::milliseconds period, int lease_ms) {
    period_ = period;
    if (lease_ms > 0) period_ = std::min(period_, std::chrono::milliseconds(std::max(50, lease_ms / 3)));
  }

  void Loop() {
    std::unique_lock<std::mutex> lock(mutex_);
    while (!stopped_) {
      lock.unlock();
      SendOnce();
      lock.lock();
      cv_.wait_for(lock, period_, [&] { return stopped_; });
    }
  }

 public:
  // Sends the current progress now (e.g. the final 100 % before completing the job).
  void SendOnce() {
    v1::HeartbeatRequest request;
    std::chrono::milliseconds timeout;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      request.set_job_id(job_id_);
      request.set_lease_id(lease_id_);
      request.set_stage(stage_);
      request.set_stage_progress(stage_fraction_);
      request.set_progress(overall_);
      for (const Stage& s : stages_) {
        v1::StageProgress* stage = request.add_stages();
        stage->set_name(s.name);
        stage->set_fraction(s.fraction);
        stage->set_seconds(std::chrono::duration<double>((s.name == stage_ ? Clock::now() : s.last) - s.first).count());
      }
      timeout = std::min(call_timeout_, std::max(period_ * 3, std::chrono::milliseconds(2000)));
      if (live_) *request.mutable_live() = live_();
    }
    v1::HeartbeatResponse response;
    auto context = connection_.NewContext(timeout);
    grpc::Status status = stub_.Heartbeat(context.get(), request, &response);
    std::lock_guard<std::mutex> lock(mutex_);
    if (status.ok()) {
      ++sent_;
      last_ok_ = Clock::now();
      if (response.cancel()) cancel_ = true;
      if (response.lease_lost()) lease_lost_ = true;
      if (response.lease_ms() > 0) {
        SetPeriod(configured_period_, response.lease_ms());
        lease_ms_ = response.lease_ms();
      }
    } else if (status.error_code() == grpc::StatusCode::NOT_FOUND ||
               status.error_code() == grpc::StatusCode::FAILED_PRECONDITION ||
               status.error_code() == grpc::StatusCode::PERMISSION_DENIED ||
               status.error_code() == grpc::StatusCode::UNAUTHENTICATED) {
      // UNAUTHENTICATED: the token was revoked (e.g. a restarted server replaced its local
      // workers' token): nothing this worker uploads would be accepted.
      // The server no longer knows this lease as ours.
      spdlog::warn("job {}: heartbeat refused ({}), treating the lease as lost", job_id_, status.error_message());
      lease_lost_ = true;
    } else {
      spdlog::warn("job {}: heartbeat failed: {}", job_id_, status.error_message());
    }
  }

 private:
  const client::Connection& connection_;
  v1::Worker::Stub& stub_;
  const std::string job_id_;
  const std::string lease_id_;
  const std::chrono::milliseconds call_timeout_;
  std::chrono::milliseconds configured_period_{1000};
  std::chrono::milliseconds period_{1000};
  int64_t lease_ms_ = 0;
  Clock::time_point last_ok_;
  std::mutex mutex_;
  std::condition_variable cv_;
  bool stopped_ = false;
  std::string stage_;
  double stage_fraction_ = 0.0;
  double overall_ = 0.0;
  std::vector<Stage> stages_;
  std::function<v1::LiveProgress()> live_;
  std::atomic<bool> cancel_{false};
  std::atomic<bool> lease_lost_{false};
  std::atomic<int> sent_{0};
  std::thread thread_;
};

// Uploads `in` as artifact `name`, chunked, with its XXH64 on the last message.
absl::StatusOr<v1::Artifact> UploadArtifactOnce(const client::Connection& connection, v1::Worker::Stub& stub,
                                                const v1::LeaseJobResponse& lease, const std::string& name,
                                                std::istream& in, int chunk_bytes) {
  auto context = connection.NewContext(std::chrono::milliseconds(0));
  v1::UploadArtifactResponse response;
  auto writer = stub.UploadArtifact(context.get(), &response);
  XXH64_state_t* state = XXH64_createState();
  XXH64_reset(state, 0);
  std::string buffer(static_cast<size_t>(chunk_bytes), '\0');
  bool first = true;
  bool write_ok = true;
  for (;;) {
    in.read(buffer.data(), chunk_bytes);
    const std::streamsize got = in.gcount();
    const bool last = got < chunk_bytes || in.peek() == std::istream::traits_type::eof();
    v1::UploadArtifactRequest request;
    if (first) {
      request.set_job_id(lease.job().job_id());
      request.set_lease_id(lease.lease_id());
      request.set_name(name);
      first = false;
    }
    if (got > 0) {
      request.set_data(buffer.data(), static_cast<size_t>(got));
      XXH64_update(state, buffer.data(), static_cast<size_t>(got));
    }
    if (last) request.set_xxh64(XXH64_digest(state));
    if (!writer->Write(request)) {
      write_ok = false;
      break;
    }
    if (last) break;
  }
  XXH64_freeState(state);
  if (write_ok) writer->WritesDone();
  RETURN_IF_ERROR(client::FromGrpc(writer->Finish()));
  return response.artifact();
}

// An artifact's content: a file the pipeline wrote, or bytes in memory (previews).
struct ArtifactContent {
  std::string name;
  std::optional<fs::path> path;
  std::string bytes;
};

// Uploads one artifact, retrying transient failures (the server restarting) while the lease may
// be live.
absl::Status UploadArtifact(const client::Connection& connection, v1::Worker::Stub& stub,
                            const v1::LeaseJobResponse& lease, const ArtifactContent& content,
                            const RunnerOptions& options, Heartbeater& heartbeater) {
  client::Backoff backoff(std::chrono::milliseconds(200), std::chrono::milliseconds(5000));
  for (int attempt = 0;; ++attempt) {
    std::ifstream file;
    std::istringstream memory;
    std::istream* in = &memory;
    if (content.path) {
      file.open(*content.path, std::ios::binary);
      if (!file) return absl::InternalError("cannot read " + content.path->string());
      in = &file;
    } else {
      memory.str(content.bytes);
    }
    auto artifact = UploadArtifactOnce(connection, stub, lease, content.name, *in, options.upload_chunk_bytes);
    if (artifact.ok()) return absl::OkStatus();
    if (!client::IsTransient(artifact.status()) || (attempt >= options.max_retries && !heartbeater.LeaseMayBeLive())) {
      return artifact.status();
    }
    std::this_thread::sleep_for(backoff.Next());
  }
}

// Uploads one preview (on the pipeline's preview thread, one at a time): the trajectory, the mesh,
// then preview.json (sequence, frames, timestamp), so whoever reads preview.json finds the mesh and
// trajectory of that sequence or a newer one. The server replaces artifacts of the same name.
absl::Status UploadPreview(const PipelinePreview& preview,
                           const std::function<absl::Status(const ArtifactContent&)>& upload) {
  RETURN_IF_ERROR(upload({"preview_trajectory.txt", std::nullopt, preview.trajectory_tum}));
  if (!preview.mesh_drc.empty()) RETURN_IF_ERROR(upload({"preview_mesh.drc", std::nullopt, preview.mesh_drc}));
  const nlohmann::json index = {{"sequence", preview.sequence},
                                {"frames_processed", preview.frames_processed},
                                {"newest_frame_timestamp", preview.newest_frame_timestamp}};
  return upload({"preview.json", std::nullopt, index.dump()});
}

// p-th quantile (0..1) of `values` (nearest rank); 0 when empty.
double Quantile(std::vector<double> values, double p) {
  if (values.empty()) return 0.0;
  std::sort(values.begin(), values.end());
  const size_t rank = static_cast<size_t>(std::ceil(p * static_cast<double>(values.size())));
  return values[std::clamp<size_t>(rank, 1, values.size()) - 1];
}

int64_t SteadyMs() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(Clock::now().time_since_epoch()).count();
}

v1::LiveProgress LiveProgressOf(const LiveSourceStats& stats, int preview_sequence) {
  v1::LiveProgress live;
  live.set_frames_received(stats.frames_received);
  live.set_frames_processed(stats.frames_processed);
  live.set_newest_frame_index(stats.newest_processed_index);
  live.set_newest_frame_timestamp(stats.newest_processed_timestamp);
  live.set_lag_seconds(stats.lag_seconds);
  live.set_max_lag_seconds(stats.max_lag_seconds);
  live.set_preview_sequence(preview_sequence);
  live.set_sequence_complete(stats.complete);
  return live;
}

// report.json's "live" object: how far behind the capture the worker ran, per frame (seconds from
// a frame's arrival at the worker to its tracking), and the previews it published.
nlohmann::json LiveReport(const SessionFrameSource& frames, int previews) {
  const std::vector<double> lag = frames.Latencies();
  return {{"frames_processed", lag.size()},   {"lag_p50_s", Quantile(lag, 0.5)}, {"lag_p90_s", Quantile(lag, 0.9)},
          {"lag_p99_s", Quantile(lag, 0.99)}, {"lag_max_s", Quantile(lag, 1.0)}, {"previews", previews}};
}

absl::Status WriteReport(const fs::path& path, const nlohmann::json& report) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << report.dump(2) << "\n";
  out.close();
  if (!out) return absl::InternalError("cannot write " + path.string());
  return absl::OkStatus();
}

}  // namespace

const char* JobOutcomeName(JobOutcome outcome) {
  switch (outcome) {
    case JobOutcome::kSucceeded:
      return "succeeded";
    case JobOutcome::kFailed:
      return "failed";
    case JobOutcome::kCanceled:
      return "canceled";
    case JobOutcome::kLeaseLost:
      return "lease_lost";
    case JobOutcome::kAbandoned:
      return "abandoned";
  }
  return "unknown";
}

bool RunnerOptions::Check(std::string* why) const {
  if (!channel.Check(why)) return false;
  if (threads < 0) {
    *why = "threads must be >= 0";
    return false;
  }
  if (lease_wait_ms < 0 || heartbeat_period.count() <= 0 || upload_chunk_bytes < 1024 || drain_seconds < 0 ||
      max_retries < 0) {
    *why = "lease wait, heartbeat period, chunk size, drain time or retries out of range";
    return false;
  }
  if (!(preview_interval_s >= 0) || live_idle_timeout.count() < 0) {
    *why = "preview interval and live idle timeout must be >= 0";
    return false;
  }
  return true;
}

Runner::Runner(RunnerOptions options, JobPipelineFn pipeline)
    : Runner(std::move(options),
             [pipeline = std::move(pipeline)](FrameSource& source, const std::string& options_json,
                                              const std::string& output_dir, const JobHooks& hooks) {
               return pipeline(source, options_json, output_dir, hooks.progress);
             }) {}

Runner::Runner(RunnerOptions options, HookedJobPipelineFn pipeline)
    : options_(std::move(options)), pipeline_(std::move(pipeline)) {
  if (options_.worker_id.empty()) options_.worker_id = DefaultWorkerId();
  if (options_.scratch_dir.empty()) options_.scratch_dir = (fs::temp_directory_path() / "rgbd-worker").string();
  std::string why;
  if (!options_.Check(&why)) {
    connection_status_ = absl::InvalidArgumentError(why);
    return;
  }
  auto connection = client::Connection::Open(options_.channel);
  if (connection.ok()) {
    connection_.emplace(*std::move(connection));
  } else {
    connection_status_ = connection.status();
  }
}

absl::Status Runner::Run(const std::atomic<bool>& stop) {
  RETURN_IF_ERROR(connection_status_);
  client::Backoff backoff(std::chrono::milliseconds(200), std::chrono::milliseconds(5000));
  while (!stop.load()) {
    absl::StatusOr<std::optional<JobReport>> report = RunOnce(stop);
    if (report.ok()) {
      backoff = client::Backoff(std::chrono::milliseconds(200), std::chrono::milliseconds(5000));
      continue;
    }
    if (report.status().code() == absl::StatusCode::kUnauthenticated ||
        report.status().code() == absl::StatusCode::kPermissionDenied) {
      return report.status();
    }
    // The server is away (restart, network): wait and lease again.
    spdlog::warn("lease failed: {}", std::string(report.status().message()));
    const auto until = Clock::now() + backoff.Next();
    while (!stop.load() && Clock::now() < until) std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return absl::OkStatus();
}

absl::StatusOr<std::optional<JobReport>> Runner::RunOnce(const std::atomic<bool>& stop) {
  RETURN_IF_ERROR(connection_status_);
  auto stub = v1::Worker::NewStub(connection_->channel());
  v1::LeaseJobRequest request;
  request.set_worker_id(options_.worker_id);
  request.set_wait_ms(options_.lease_wait_ms);
  v1::LeaseJobResponse lease;
  auto context = connection_->NewContext(std::chrono::milliseconds(options_.lease_wait_ms) + options_.call_timeout);
  RETURN_IF_ERROR(client::FromGrpc(stub->LeaseJob(context.get(), request, &lease)));
  if (lease.lease_id().empty()) return std::optional<JobReport>();
  JobReport report = RunJob(lease, stop);
  ++jobs_run_;
  spdlog::info("job {}: {} in {:.1f} s{}", report.job_id, JobOutcomeName(report.outcome), report.seconds,
               report.error.empty() ? "" : ": " + report.error);
  return std::optional<JobReport>(report);
}

JobReport Runner::RunJob(const v1::LeaseJobResponse& lease, const std::atomic<bool>& stop) {
  const Clock::time_point start = Clock::now();
  const client::Connection& connection = *connection_;
  auto stub = v1::Worker::NewStub(connection.channel());
  JobReport report;
  report.job_id = lease.job().job_id();
  spdlog::info("job {}: leased (session {}, {} frames, lease {} ms)", report.job_id, lease.session().session_id(),
               lease.session().stored_frames(), lease.lease_ms());
  const fs::path scratch = fs::path(options_.scratch_dir) / fmt::format("{}-{}", report.job_id, lease.lease_id());
  const fs::path output = scratch / "out";
  std::error_code ec;
  fs::remove_all(scratch, ec);

  Heartbeater heartbeater(connection, *stub, lease, options_.heartbeat_period, options_.call_timeout);
  // Called from the pipeline's threads and the frame source's waits, hence atomic.
  std::atomic<int64_t> stop_seen_ms{-1};  // when the stop request was first seen (steady ms)
  auto must_stop = [&] {
    if (heartbeater.cancel() || heartbeater.lease_lost()) return true;
    if (!stop.load()) return false;
    const int64_t now = SteadyMs();
    int64_t unset = -1;
    stop_seen_ms.compare_exchange_strong(unset, now);
    return (now - stop_seen_ms.load()) / 1000.0 > options_.drain_seconds;
  };
  auto fail = [&](const std::string& error, bool retryable) {
    report.outcome = JobOutcome::kFailed;
    report.error = error;
    report.retryable = retryable;
  };

  absl::Status status;
  nlohmann::json result_report;
  heartbeater.Update("fetch", 0.0, 0.0);
  SessionSourceOptions source_options;
  source_options.max_retries = options_.max_retries;
  source_options.live_idle_timeout = options_.live_idle_timeout;
  source_options.stop = must_stop;
  auto source = SessionFrameSource::Open(connection, lease, (scratch / "session").string(), source_options);
  if (!source.ok()) {
    status = source.status();
  } else {
    SessionFrameSource& frames = **source;
    report.live = frames.live();
    heartbeater.Update("fetch", 1.0, 0.0);
    // Previews: the pipeline skips one while the previous is still uploading, so a slow upload
    // never holds the tracking back.
    std::atomic<int> preview_sequence{0};
    std::atomic<int> previews{0};
    if (frames.live()) heartbeater.SetLive([&] { return LiveProgressOf(frames.Stats(), preview_sequence.load()); });
    JobHooks hooks;
    hooks.live = frames.live();
    hooks.preview_interval_s = frames.live() ? options_.preview_interval_s : 0.0;
    hooks.progress = [&](const std::string& stage, double stage_fraction, double overall) {
      heartbeater.Update(stage, stage_fraction, overall);
      return !must_stop();
    };
    hooks.frame_tracked = [&](size_t frames_processed, double) { frames.MarkProcessed(frames_processed); };
    hooks.preview = [&](const PipelinePreview& preview) {
      const absl::Status uploaded = UploadPreview(preview, [&](const ArtifactContent& content) {
        return UploadArtifact(connection, *stub, lease, content, options_, heartbeater);
      });
      if (uploaded.ok()) {
        preview_sequence = preview.sequence;
        ++previews;
      } else {
        spdlog::warn("job {}: preview {} not uploaded: {}", report.job_id, preview.sequence,
                     std::string(uploaded.message()));
      }
    };
    auto ran = pipeline_(frames, lease.session().pipeline_options_json(), output.string(), hooks);
    report.previews = previews.load();
    report.frames = static_cast<int>(frames.size());
    if (ran.ok()) {
      result_report = *std::move(ran);
      if (frames.live()) {
        result_report["live"] = LiveReport(frames, previews.load());
        status = WriteReport(output / "report.json", result_report);
      }
    } else {
      status = ran.status();
    }
    if (frames.live()) {
      heartbeater.SendOnce();  // the final frames processed and lag
      heartbeater.SetLive(nullptr);
    }
  }

  if (heartbeater.cancel()) {
    report.outcome = JobOutcome::kCanceled;
    report.error = "canceled";
  } else if (heartbeater.lease_lost()) {
    report.outcome = JobOutcome::kLeaseLost;
    report.error = "lease lost";
  } else if (!status.ok() && stop.load() && status.code() == absl::StatusCode::kCancelled) {
    report.outcome = JobOutcome::kAbandoned;
    report.error = "worker stopped";
    report.retryable = true;
  } else if (!status.ok()) {
    fail(std::string(absl::StatusCodeToString(status.code())) + ": " + std::string(status.message()),
         !IsBadScan(status.code()));
  } else {
    // Upload every file the pipeline wrote, report.json last (the job's result).
    std::vector<fs::path> files;
    for (const fs::directory_entry& entry : fs::directory_iterator(output, ec)) {
      if (entry.is_regular_file() && entry.path().filename().string()[0] != '.') files.push_back(entry.path());
    }
    std::sort(files.begin(), files.end(), [](const fs::path& a, const fs::path& b) {
      const bool a_report = a.filename() == "report.json", b_report = b.filename() == "report.json";
      return a_report != b_report ? b_report : a < b;
    });
    heartbeater.Update("upload", 0.0, 1.0);
    absl::Status upload_status;
    for (size_t i = 0; i < files.size() && upload_status.ok() && !heartbeater.cancel() && !heartbeater.lease_lost();
         ++i) {
      upload_status =
          UploadArtifact(connection, *stub, lease, {files[i].filename().string(), files[i], ""}, options_, heartbeater);
      if (upload_status.ok()) ++report.artifacts;
      heartbeater.Update("upload", static_cast<double>(i + 1) / files.size(), 1.0);
    }
    if (heartbeater.cancel()) {
      report.outcome = JobOutcome::kCanceled;
    } else if (heartbeater.lease_lost()) {
      report.outcome = JobOutcome::kLeaseLost;
    } else if (!upload_status.ok()) {
      fail("uploading the artifacts: " + std::string(upload_status.message()), true);
    } else {
      heartbeater.Update("upload", 1.0, 1.0);
      heartbeater.SendOnce();  // the final per-stage progress, before the job leaves `running`
      std::string report_json = result_report.dump();
      std::ifstream in(output / "report.json", std::ios::binary);
      if (in) report_json.assign(std::istreambuf_iterator<char>(in), {});
      v1::CompleteJobRequest complete;
      complete.set_job_id(report.job_id);
      complete.set_lease_id(lease.lease_id());
      complete.set_report_json(report_json);
      v1::Job job;
      absl::Status done;
      client::Backoff backoff(std::chrono::milliseconds(200), std::chrono::milliseconds(5000));
      for (int attempt = 0;; ++attempt) {
        auto context = connection.NewContext(options_.call_timeout);
        done = client::FromGrpc(stub->CompleteJob(context.get(), complete, &job));
        if (done.ok() || !client::IsTransient(done) ||
            (attempt >= options_.max_retries && !heartbeater.LeaseMayBeLive())) {
          break;
        }
        std::this_thread::sleep_for(backoff.Next());
      }
      if (done.ok()) {
        report.outcome = JobOutcome::kSucceeded;
      } else {
        report.outcome = JobOutcome::kLeaseLost;
        report.error = "completing the job: " + std::string(done.message());
      }
    }
  }
  report.heartbeats = heartbeater.sent();
  heartbeater.Stop();

  if (report.outcome == JobOutcome::kFailed || report.outcome == JobOutcome::kAbandoned) {
    v1::FailJobRequest request;
    request.set_job_id(report.job_id);
    request.set_lease_id(lease.lease_id());
    request.set_error(report.error);
    request.set_retryable(report.retryable);
    v1::Job job;
    for (int attempt = 0; attempt <= options_.max_retries; ++attempt) {
      auto context = connection.NewContext(options_.call_timeout);
      absl::Status failed = client::FromGrpc(stub->FailJob(context.get(), request, &job));
      if (failed.ok() || !client::IsTransient(failed)) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(200 << std::min(attempt, 4)));
    }
  }
  if (!options_.keep_scratch) fs::remove_all(scratch, ec);
  report.seconds = SecondsSince(start);
  return report;
}

}  // namespace rgbd::runner

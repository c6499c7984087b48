// The worker's job loop (docs/CONTRACT.md `rgbd-worker`, issue 4).
//
// Runner::Run leases a job (Worker.LeaseJob, a long-poll, so an idle worker does not spin),
// streams its session's frames into the scratch folder (SessionFrameSource), runs the pipeline
// with a progress callback, uploads every file the pipeline wrote (Worker.UploadArtifact, chunked,
// with XXH64) and completes the job with report.json, or fails it with the pipeline's message.
//
// Heartbeats: a background thread sends the latest progress every `heartbeat_period` (or a third
// of the lease, if shorter), so even a stage that never calls back keeps its lease. When a
// heartbeat answers `cancel` or `lease_lost`, the progress callback returns false and the pipeline
// stops at its next check; nothing is uploaded then.
//
// Live jobs (issue 13, docs/live.md): the session's frames are followed while the pipeline runs
// (SessionFrameSource), each heartbeat carries a v1::LiveProgress (frames received and processed,
// lag), and the pipeline's previews are uploaded as preview_trajectory.txt, preview_mesh.drc and
// preview.json (their sequence number) from the pipeline's preview thread. report.json gains a
// "live" object with the per-frame lag distribution.
//
// A job's own error (a bad scan, a pipeline failure) fails that job, never the worker: only a
// refused token ends Run with an error. Stop (e.g. SIGTERM): no new lease; the current job gets
// `drain_seconds` to finish, then it is abandoned (failed as retryable, so it is leased again).
#pragma once

#include <atomic>
#include <chrono>
#include <functional>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>

#include "absl/status/statusor.h"
#include "client/sdk/channel.h"
#include "rgbd/v1/rgbd.pb.h"
#include "worker/pipeline/pipeline.h"

namespace rgbd::runner {

struct RunnerOptions {
  client::ChannelOptions channel;  // server, token, TLS
  std::string worker_id;           // lease owner name; empty = "<hostname>-<pid>"
  std::string scratch_dir;         // per-job folders are made (and removed) here; empty = system temp
  int threads = 0;                 // pipeline threads; 0 = hardware concurrency
  int lease_wait_ms = 5000;        // long-poll of one LeaseJob call
  std::chrono::milliseconds heartbeat_period{1000};
  int upload_chunk_bytes = 1 << 20;  // artifact chunk size
  std::chrono::milliseconds call_timeout{30000};
  double drain_seconds = 30.0;  // after a stop request, time the current job gets to finish
  int max_retries = 5;          // per transfer (frames, artifacts), on transient errors
  bool keep_scratch = false;    // keep the per-job folders (debugging)
  // Live jobs: a preview every this many seconds unless the job's options set
  // preview_interval_s; 0 = none.
  double preview_interval_s = 5.0;  // a preview costs ~0.3 s of the frame loop (meshing), 14-21 % at 2 s
  // Live jobs: how long to wait for the next frame of an uncommitted session (the capture client
  // disconnected) before the job fails; 0 = forever.
  std::chrono::milliseconds live_idle_timeout{std::chrono::minutes(2)};

  bool Check(std::string* why) const;
};

// Runs one job's pipeline: parses the job's options JSON, reads the frames from `source`, writes
// the artifacts into `output_dir` and returns the report (report.json's content). `progress`
// returns false when the job must stop. A status of kInvalidArgument, kFailedPrecondition,
// kOutOfRange, kNotFound, kDataLoss or kUnimplemented means the scan itself is bad (not retried);
// any other error is treated as transient.
using JobPipelineFn =
    std::function<absl::StatusOr<nlohmann::json>(FrameSource& source, const std::string& options_json,
                                                 const std::string& output_dir, const ProgressCallback& progress)>;

// What a job's pipeline gets besides its frames and options: the pipeline's hooks (progress,
// frames tracked, previews) and whether the session is live.
struct JobHooks : PipelineHooks {
  bool live = false;                // the session is live (still growing when the job starts)
  double preview_interval_s = 0.0;  // default preview interval (the job's options may override it)
};
// A JobPipelineFn that also produces previews (DefaultJobPipeline).
using HookedJobPipelineFn = std::function<absl::StatusOr<nlohmann::json>(
    FrameSource& source, const std::string& options_json, const std::string& output_dir, const JobHooks& hooks)>;

enum class JobOutcome { kSucceeded, kFailed, kCanceled, kLeaseLost, kAbandoned };
const char* JobOutcomeName(JobOutcome outcome);

struct JobReport {
  std::string job_id;
  JobOutcome outcome = JobOutcome::kFailed;
  std::string error;       // why it failed (empty on success)
  bool retryable = false;  // as sent with FailJob
  int frames = 0;
  int artifacts = 0;
  int heartbeats = 0;
  double seconds = 0.0;
  bool live = false;
  int previews = 0;  // previews uploaded (live jobs)
};

class Runner {
 public:
  Runner(RunnerOptions options, HookedJobPipelineFn pipeline);
  // A pipeline without previews (tests' stand-ins).
  Runner(RunnerOptions options, JobPipelineFn pipeline);

  // Leases and runs jobs until `stop` becomes true. Returns OK after a clean stop, or the error
  // that makes working impossible (a refused token, bad options).
  absl::Status Run(const std::atomic<bool>& stop);

  // One LeaseJob long-poll and, when a job came, its whole run. nullopt when no job came.
  absl::StatusOr<std::optional<JobReport>> RunOnce(const std::atomic<bool>& stop);

  const std::string& worker_id() const { return options_.worker_id; }
  int jobs_run() const { return jobs_run_; }

 private:
  JobReport RunJob(const v1::LeaseJobResponse& lease, const std::atomic<bool>& stop);

  RunnerOptions options_;
  HookedJobPipelineFn pipeline_;
  std::optional<client::Connection> connection_;
  absl::Status connection_status_;
  int jobs_run_ = 0;
};

}  // namespace rgbd::runner

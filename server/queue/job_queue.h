// The job queue: a job's life is queued -> running -> succeeded | failed | canceled.
//
// - Lease(): the oldest queued job becomes running under a fresh lease (id, owner, expiry =
//   now + lease_ms); attempts counts leases. A job is never leased twice at once: the state
//   change and the lease are one transaction.
// - A running job whose lease passes its expiry (no heartbeat) goes back to queued, or to failed
//   with the reason once it has used max_attempts leases.
// - Heartbeat() extends the lease and records progress; the overall progress never decreases.
// - Cancel() of a queued job ends it at once; of a running job it ends it too (state canceled) and
//   the lease holder is told at its next heartbeat (HeartbeatResult::cancel).
// - Every transition is one transaction and takes its time from the injected Clock.
//
// Get() is served from an in-memory status cache, invalidated by every transition of this queue
// (the only writer of the jobs table), so status polls do not touch SQLite.
//
// Thread safety: all methods may be called concurrently.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "server/store/clock.h"
#include "server/store/sqlite_db.h"

namespace rgbd::server {

// Values equal rgbd.v1.JobState.
enum class JobState { kQueued = 1, kRunning = 2, kSucceeded = 3, kFailed = 4, kCanceled = 5 };
// "queued", "running", "succeeded", "failed", "canceled".
const char* JobStateName(JobState state);
bool IsTerminal(JobState state);

struct StageRecord {
  std::string name;
  double fraction = 0.0;   // 0..1 within the stage
  double seconds = 0.0;    // time spent in the stage so far
};

struct JobRecord {
  std::string id;
  std::string session_id;
  int64_t owner = 0;                 // token id of the session's creator
  std::string name;
  JobState state = JobState::kQueued;
  std::string stage;
  double stage_progress = 0.0;
  double progress = 0.0;             // overall 0..1, monotonic
  std::vector<StageRecord> stages;
  std::string error;
  int attempts = 0;
  std::string lease_id;
  std::string lease_owner;           // worker id
  int64_t lease_expiry_ms = 0;
  int64_t heartbeat_ms = 0;
  bool cancel_requested = false;
  int32_t frames = 0;
  std::string report_json;
  int64_t created_ms = 0;
  int64_t started_ms = 0;            // first lease
  int64_t finished_ms = 0;
  int64_t updated_ms = 0;
};

struct NewJob {
  std::string id;
  std::string session_id;
  int64_t owner = 0;
  std::string name;
  int32_t frames = 0;
};

struct QueueOptions {
  int64_t lease_ms = 30'000;   // a lease not renewed by a heartbeat within this expires
  int max_attempts = 3;        // leases a job may use before it fails (lease expiry or retryable failure)
  bool status_cache = true;    // Get() from the in-memory status cache; false: every Get reads SQLite
                               // (kept to measure against, tests/bench/jobs_benchmark.cc)
  bool Check(std::string* why) const;
};

struct LeaseGrant {
  JobRecord job;
  std::string lease_id;
  int64_t lease_ms = 0;
};

struct ProgressUpdate {
  std::string stage;
  double stage_progress = 0.0;
  double progress = 0.0;
  std::vector<StageRecord> stages;  // empty: keep the stored list
};

struct HeartbeatResult {
  bool cancel = false;       // the job was canceled: stop
  bool lease_lost = false;   // the lease expired or belongs to someone else: stop, do not upload
  int64_t lease_ms = 0;
};

class JobQueue {
 public:
  virtual ~JobQueue() = default;
  // Adds a queued job; idempotent by id (returns the existing job).
  virtual absl::StatusOr<JobRecord> Enqueue(const NewJob& job) = 0;
  virtual absl::StatusOr<std::optional<JobRecord>> Get(const std::string& id) = 0;
  // Newest first. owner < 0: everyone's; state nullopt: any.
  virtual absl::StatusOr<std::vector<JobRecord>> List(int64_t owner, std::optional<JobState> state,
                                                      int limit) = 0;
  // Expires overdue leases, then leases the oldest queued job, if any.
  virtual absl::StatusOr<std::optional<LeaseGrant>> TryLease(const std::string& worker_id) = 0;
  // Like TryLease but waits up to wait_ms for a job (condition variable, no busy loop); returns
  // nullopt on timeout or after Shutdown().
  virtual absl::StatusOr<std::optional<LeaseGrant>> Lease(const std::string& worker_id,
                                                          int64_t wait_ms) = 0;
  virtual absl::StatusOr<HeartbeatResult> Heartbeat(const std::string& id,
                                                    const std::string& lease_id,
                                                    const ProgressUpdate& update) = 0;
  // OK when `lease_id` is the live lease of running job `id`; FAILED_PRECONDITION otherwise.
  virtual absl::Status CheckLease(const std::string& id, const std::string& lease_id) = 0;
  virtual absl::StatusOr<JobRecord> Complete(const std::string& id, const std::string& lease_id,
                                             const std::string& report_json) = 0;
  // retryable and attempts left: back to queued; else failed with `error`.
  virtual absl::StatusOr<JobRecord> Fail(const std::string& id, const std::string& lease_id,
                                         const std::string& error, bool retryable) = 0;
  // Cancels a queued or running job; a finished job is returned unchanged.
  virtual absl::StatusOr<JobRecord> Cancel(const std::string& id) = 0;
  virtual absl::Status SetFrames(const std::string& id, int32_t frames) = 0;
  // Drops the cached status of job `id` and wakes the waiters, after its row was removed outside
  // the queue (MetadataStore::DeleteSessionData, in the same database): Get() then finds nothing.
  virtual void ForgetJob(const std::string& id) = 0;
  // Re-queues (or fails) running jobs whose lease expired; returns how many changed.
  virtual absl::StatusOr<int> ExpireLeases() = 0;
  // A counter bumped by every change; WaitForChange blocks until it differs from `seen` or
  // timeout_ms pass, and returns it.
  virtual uint64_t version() const = 0;
  virtual uint64_t WaitForChange(uint64_t seen, int64_t timeout_ms) = 0;
  // Wakes every waiter and makes Lease() return nullopt from now on (draining).
  virtual void Shutdown() = 0;
};

std::unique_ptr<JobQueue> NewSqliteJobQueue(SqliteDb* db, const Clock* clock,
                                            const QueueOptions& options);

}  // namespace rgbd::server

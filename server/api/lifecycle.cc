#include "server/api/lifecycle.h"

#include <chrono>

#include <spdlog/spdlog.h>

#include "absl/strings/str_cat.h"
#include "common/util/status_macros.h"

namespace rgbd::server {
namespace {

// Bounds one sweep's work: the sweep runs on one thread and holds the database mutex per
// transaction, so a long backlog is worked off over several sweeps instead of one long one.
constexpr int kSweepBatch = 200;

// Cancels the job `id` when it is queued or running; true when it did.
absl::StatusOr<bool> CancelIfActive(const ServiceDeps& deps, const std::string& id) {
  if (id.empty()) return false;
  ASSIGN_OR_RETURN(auto job, deps.queue->Get(id));
  if (!job || IsTerminal(job->state)) return false;
  ASSIGN_OR_RETURN(JobRecord canceled, deps.queue->Cancel(id));
  return canceled.state == JobState::kCanceled;
}

// Step 3 for the folders of one deletion: true when every folder is empty and its record gone.
bool RemoveBlobs(const ServiceDeps& deps, const std::vector<std::string>& prefixes) {
  bool all = true;
  for (const std::string& prefix : prefixes) {
    absl::StatusOr<int> removed = deps.blobs->DeleteAll(prefix);
    absl::Status done = removed.ok() ? deps.store->FinishDeletion(prefix) : removed.status();
    if (!done.ok()) {
      spdlog::warn("deletion of {} left for the next sweep: {}", prefix, done.ToString());
      all = false;
    }
  }
  return all;
}

}  // namespace

bool LifecycleOptions::Check(std::string* why) const {
  if (session_expiry_ms < 0 || frame_retention_ms < 0 || sweep_interval_ms < 0) {
    *why = "session_expiry_ms, frame_retention_ms and sweep_interval_ms must be >= 0 (0 = off)";
    return false;
  }
  return true;
}

absl::StatusOr<Deletion> DeleteSessionAndJob(const ServiceDeps& deps, const std::string& session_id,
                                             const std::string& job_id) {
  Deletion out;
  // The job goes first to canceled (a terminal state nothing leaves), so no worker leases it
  // again or completes it while its rows go; its worker learns at the next heartbeat.
  std::string job = job_id;
  if (job.empty() && !session_id.empty()) {
    ASSIGN_OR_RETURN(auto session, deps.store->GetSession(session_id));
    // A live session's job may exist before the session records it (JobIdForSession).
    if (session) job = session->job_id.empty() ? JobIdForSession(session->id) : session->job_id;
  }
  ASSIGN_OR_RETURN(out.canceled, CancelIfActive(deps, job));
  ASSIGN_OR_RETURN(out.data, deps.store->DeleteSessionData(session_id, job));
  if (!out.data.job_id.empty()) {
    deps.queue->ForgetJob(out.data.job_id);
    deps.ingestor->live().ForgetProgress(out.data.job_id);
  }
  deps.ingestor->ForgetUsage(out.data.owner);
  deps.ingestor->live().Changed();  // a worker following the session's frames stops waiting
  out.blobs_pending = !RemoveBlobs(deps, out.data.blob_prefixes);
  spdlog::info("deleted session {} / job {}: {} frames ({} bytes), {} artifacts{}",
               out.data.session_id.empty() ? "-" : out.data.session_id, out.data.job_id.empty() ? "-" : out.data.job_id,
               out.data.frames, out.data.bytes, out.data.artifacts, out.canceled ? ", job canceled first" : "");
  return out;
}

absl::StatusOr<Deletion> DeleteSession(const ServiceDeps& deps, const Principal& who, const std::string& session_id) {
  RETURN_IF_ERROR(RequireRole(who, {Role::kClient, Role::kAdmin}));
  ASSIGN_OR_RETURN(auto session, deps.store->GetSession(session_id));
  if (!session || !who.CanSee(session->owner)) {
    return absl::NotFoundError(absl::StrCat("no session ", session_id));
  }
  return DeleteSessionAndJob(deps, session->id, session->job_id);
}

absl::StatusOr<Deletion> DeleteJob(const ServiceDeps& deps, const Principal& who, const std::string& job_id) {
  RETURN_IF_ERROR(RequireRole(who, {Role::kClient, Role::kAdmin}));
  ASSIGN_OR_RETURN(auto job, deps.queue->Get(job_id));
  if (!job || !who.CanSee(job->owner)) return absl::NotFoundError(absl::StrCat("no job ", job_id));
  return DeleteSessionAndJob(deps, job->session_id, job->id);
}

absl::StatusOr<int> FinishPendingDeletions(const ServiceDeps& deps) {
  ASSIGN_OR_RETURN(std::vector<std::string> prefixes, deps.store->PendingDeletions());
  int finished = 0;
  absl::Status first;
  for (const std::string& prefix : prefixes) {
    absl::StatusOr<int> removed = deps.blobs->DeleteAll(prefix);
    absl::Status done = removed.ok() ? deps.store->FinishDeletion(prefix) : removed.status();
    if (done.ok()) {
      ++finished;
    } else if (first.ok()) {
      first = done;
    }
  }
  if (!first.ok()) return first;
  return finished;
}

absl::StatusOr<SweepReport> SweepOnce(const ServiceDeps& deps, const LifecycleOptions& options, int64_t now_ms) {
  SweepReport report;
  ASSIGN_OR_RETURN(report.finished_deletions, FinishPendingDeletions(deps));
  if (options.session_expiry_ms > 0) {
    ASSIGN_OR_RETURN(auto idle, deps.store->IdleUncommittedSessions(now_ms - options.session_expiry_ms, kSweepBatch));
    for (const SessionRecord& session : idle) {
      absl::StatusOr<Deletion> deleted = DeleteSessionAndJob(deps, session.id, session.job_id);
      if (deleted.ok()) {
        ++report.expired_sessions;
      } else if (!absl::IsNotFound(deleted.status())) {  // NOT_FOUND: deleted by its owner meanwhile
        return deleted.status();
      }
    }
  }
  if (options.frame_retention_ms > 0) {
    ASSIGN_OR_RETURN(auto finished, deps.store->SessionsWithFramesOfJobsFinishedBefore(
                                        now_ms - options.frame_retention_ms, kSweepBatch));
    for (const std::string& id : finished) {
      absl::StatusOr<DeletedData> data = deps.store->DeleteFrameData(id);
      if (!data.ok()) {
        if (absl::IsNotFound(data.status())) continue;
        return data.status();
      }
      deps.ingestor->ForgetUsage(data->owner);
      RemoveBlobs(deps, data->blob_prefixes);
      ++report.retained_sessions;
    }
  }
  if (report.expired_sessions || report.retained_sessions || report.finished_deletions) {
    spdlog::info(
        "lifecycle sweep: {} expired sessions deleted, frames of {} finished jobs "
        "deleted, {} pending deletions finished",
        report.expired_sessions, report.retained_sessions, report.finished_deletions);
  }
  return report;
}

LifecycleSweeper::LifecycleSweeper(ServiceDeps deps, LifecycleOptions options, const Clock* clock)
    : deps_(deps), options_(options), clock_(*clock) {
  if (options_.sweep_interval_ms > 0) thread_ = std::thread([this] { Loop(); });
}

LifecycleSweeper::~LifecycleSweeper() {
  {
    std::lock_guard lock(mutex_);
    stop_ = true;
  }
  cv_.notify_all();
  if (thread_.joinable()) thread_.join();
}

void LifecycleSweeper::Loop() {
  std::unique_lock lock(mutex_);
  while (!stop_) {
    cv_.wait_for(lock, std::chrono::milliseconds(options_.sweep_interval_ms), [&] { return stop_; });
    if (stop_) break;
    lock.unlock();
    absl::StatusOr<SweepReport> report = SweepOnce(deps_, options_, clock_.NowMs());
    if (!report.ok()) spdlog::warn("lifecycle sweep: {}", report.status().ToString());
    lock.lock();
  }
}

}  // namespace rgbd::server

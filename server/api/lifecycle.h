// Deletion, expiry and retention of captured data (issue 26): the domain functions behind the
// DeleteSession / DeleteJob RPCs and the HTTP gateway's DELETE /v1/sessions/{id} and
// DELETE /v1/jobs/{id}, and the server's periodic sweep (docs/api.md, "Deleting";
// docs/operations.md, "Deleting, expiry and retention").
//
// A deletion, crash-safe in three steps:
//   1. a queued or running job is canceled (its worker stops at its next heartbeat);
//   2. one SQLite transaction removes the rows (session, frames, job, artifacts) and records the
//      blob folders in pending_deletions: from here the quota is free and the ids are NOT_FOUND;
//   3. the folders are emptied and their records dropped.
// A crash after step 2 leaves records that the next start (ServerApp's recovery) or the next
// sweep finishes, and no row ever refers to a missing blob. The startup recovery also removes
// blobs that no row refers to.
//
// Thread safety: every function may be called concurrently with the services.
#pragma once

#include <condition_variable>
#include <cstdint>
#include <mutex>
#include <string>
#include <thread>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "server/api/services.h"
#include "server/auth/auth.h"
#include "server/store/clock.h"

namespace rgbd::server {

struct LifecycleOptions {
  // An uncommitted session whose last activity (creation or newest frame) is older than this is
  // deleted with its frames (an abandoned upload must not hold the token's quota forever).
  // 0 = never.
  int64_t session_expiry_ms = int64_t{24} * 3600 * 1000;
  // The frames of a job that finished (succeeded, failed or canceled) this long ago are deleted;
  // the session, the job and its artifacts stay. 0 = frames are kept.
  int64_t frame_retention_ms = 0;
  // How often the server sweeps for both and retries deletions whose blobs could not all be
  // removed. 0 = no sweep (deletions by request still work).
  int64_t sweep_interval_ms = 60'000;
  bool Check(std::string* why) const;
};

// What a deletion did.
struct Deletion {
  DeletedData data;            // the rows removed: ids, frames, bytes, artifacts
  bool canceled = false;       // the job was queued or running and was canceled first
  bool blobs_pending = false;  // some blobs could not be removed yet (logged); the sweep or the
                               // next start removes them. The quota is free either way.
};

// `rgbd delete SESSION`: the session, its frames, its job (canceled first when queued or
// running) and the job's artifacts. The caller must be the owner or an admin: NOT_FOUND
// otherwise (exactly like an id that does not exist), PERMISSION_DENIED for a worker token.
absl::StatusOr<Deletion> DeleteSession(const ServiceDeps& deps, const Principal& who, const std::string& session_id);
// `rgbd delete JOB`: the job and its artifacts, its session and the session's frames; the same
// rules as DeleteSession.
absl::StatusOr<Deletion> DeleteJob(const ServiceDeps& deps, const Principal& who, const std::string& job_id);

// The deletion itself, without the caller's checks (expiry): either id may be empty or name
// nothing; NOT_FOUND when neither exists.
absl::StatusOr<Deletion> DeleteSessionAndJob(const ServiceDeps& deps, const std::string& session_id,
                                             const std::string& job_id);

// Empties the blob folders recorded in pending_deletions and drops their records. Returns how
// many were finished; the first failure is returned after trying every folder.
absl::StatusOr<int> FinishPendingDeletions(const ServiceDeps& deps);

struct SweepReport {
  int expired_sessions = 0;    // uncommitted sessions deleted by session_expiry_ms
  int retained_sessions = 0;   // sessions whose frames went by frame_retention_ms
  int finished_deletions = 0;  // blob folders of earlier deletions emptied now
};

// One sweep at `now_ms`: expired sessions, retention, unfinished deletions (at most a few hundred
// of each, so a sweep stays short; the next one goes on).
absl::StatusOr<SweepReport> SweepOnce(const ServiceDeps& deps, const LifecycleOptions& options, int64_t now_ms);

// Runs SweepOnce every sweep_interval_ms (time from `clock`) on its own thread until destroyed.
class LifecycleSweeper {
 public:
  LifecycleSweeper(ServiceDeps deps, LifecycleOptions options, const Clock* clock);
  ~LifecycleSweeper();
  LifecycleSweeper(const LifecycleSweeper&) = delete;
  LifecycleSweeper& operator=(const LifecycleSweeper&) = delete;

 private:
  void Loop();
  const ServiceDeps deps_;
  const LifecycleOptions options_;
  const Clock& clock_;
  std::mutex mutex_;
  std::condition_variable cv_;
  bool stop_ = false;  // guarded by mutex_
  std::thread thread_;
};

}  // namespace rgbd::server

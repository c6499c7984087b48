// The server's metadata: tokens, capture sessions, their frames, job artifacts. The job queue is
// a separate interface (server/queue/job_queue.h) that may share the same database.
//
// Thread safety: every method may be called from any thread; each is one atomic transaction.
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

enum class Role { kClient, kWorker, kAdmin };
const char* RoleName(Role role);
absl::StatusOr<Role> ParseRole(const std::string& name);

struct TokenRecord {
  int64_t id = 0;
  std::string name;
  Role role = Role::kClient;
  int64_t created_ms = 0;
  bool revoked = false;
};

struct SessionRecord {
  std::string id;
  int64_t owner = 0;                 // TokenRecord::id of the creator
  std::string client_key;            // idempotency key, unique per owner when non-empty
  std::string name;
  std::string device;
  std::string calibration;           // serialized rgbd.v1.SensorCalibration
  int32_t expected_frames = 0;       // frame indices are 0 .. expected_frames-1
  int color_codec = 0;               // rgbd.v1.ColorCodec value
  int depth_codec = 0;               // rgbd.v1.DepthCodec value
  int color_width = 0, color_height = 0;  // pixels
  int depth_width = 0, depth_height = 0;  // pixels
  std::string pipeline_options_json;
  bool live = false;
  bool committed = false;
  std::string job_id;                // set once committed (or at the first frame when live)
  int64_t created_ms = 0;
};

struct StoredFrame {
  std::string session_id;
  int32_t index = 0;
  double color_timestamp = 0.0;      // seconds
  double depth_timestamp = 0.0;      // seconds
  uint64_t color_xxh64 = 0;
  uint64_t depth_xxh64 = 0;
  int64_t color_size = 0;            // bytes
  int64_t depth_size = 0;            // bytes
  std::string blob;                  // blob key: colour bytes followed by depth bytes
  int64_t created_ms = 0;
};

struct SessionCounts {
  int32_t frames = 0;
  int64_t bytes = 0;                 // colour + depth payload bytes
};

// What one token has stored: its sessions and the colour + depth payload bytes of their frames
// (the per-token limits of docs/api.md).
struct OwnerUsage {
  int64_t sessions = 0;
  int64_t bytes = 0;
};

struct ArtifactRecord {
  std::string job_id;
  std::string name;
  int64_t size = 0;
  uint64_t xxh64 = 0;
  std::string content_type;
  std::string blob;
  int64_t created_ms = 0;
};

// What one deletion removed (DeleteSessionData, DeleteFrameData). Every row is gone when it
// returns; the blob folders are recorded in pending_deletions until FinishDeletion().
struct DeletedData {
  std::string session_id;                  // the session whose rows went ("" when it had none left)
  std::string job_id;                      // the job whose row went ("" when there was none)
  int64_t owner = 0;                       // token id of the session's (or job's) owner
  int32_t frames = 0;                      // frame rows removed
  int64_t bytes = 0;                       // their colour + depth payload bytes
  int32_t artifacts = 0;                   // artifact rows removed
  std::vector<std::string> blob_prefixes;  // blob folders to empty ("frames/<id>/", "artifacts/<id>/")
};

enum class InsertFrameResult {
  kStored,          // recorded now
  kDuplicate,       // the index was stored with the same checksums; nothing changed
  kConflict,        // the index was stored with other checksums; nothing changed
  kUnknownSession,
  kCommitted,       // the session no longer accepts frames
};

class MetadataStore {
 public:
  virtual ~MetadataStore() = default;

  // Tokens (only hashes are stored).
  virtual absl::StatusOr<TokenRecord> CreateToken(const std::string& name, Role role,
                                                  const std::string& hash) = 0;
  virtual absl::StatusOr<std::optional<TokenRecord>> FindToken(const std::string& hash) = 0;
  // Revokes every token of that name; returns how many.
  virtual absl::StatusOr<int> RevokeTokens(const std::string& name) = 0;

  // Sessions. CreateSession returns the existing session when the owner already used
  // session.client_key (the bool is false then). With max_sessions_of_owner > 0 a new session
  // that would give the owner more than that many is refused (RESOURCE_EXHAUSTED, the limit
  // named), in the same transaction; resuming an existing one by its key is always allowed.
  struct Created {
    SessionRecord session;
    bool created = false;
  };
  virtual absl::StatusOr<Created> CreateSession(const SessionRecord& session,
                                                int64_t max_sessions_of_owner = 0) = 0;
  virtual absl::StatusOr<OwnerUsage> UsageOf(int64_t owner) = 0;
  virtual absl::StatusOr<std::optional<SessionRecord>> GetSession(const std::string& id) = 0;
  // Newest first; owner < 0 lists everyone's.
  virtual absl::StatusOr<std::vector<SessionRecord>> ListSessions(int64_t owner, int limit) = 0;
  virtual absl::StatusOr<SessionCounts> CountFrames(const std::string& session_id) = 0;
  // Marks the session committed with that job id (idempotent: a committed session keeps its
  // first job id, which is returned).
  virtual absl::StatusOr<std::string> CommitSession(const std::string& session_id,
                                                    const std::string& job_id) = 0;
  // Records the job of a live session (before it is committed).
  virtual absl::Status SetSessionJob(const std::string& session_id, const std::string& job_id) = 0;

  // Frames. InsertFrame checks the session and the index in the same transaction.
  virtual absl::StatusOr<InsertFrameResult> InsertFrame(const StoredFrame& frame) = 0;
  // Group commit: the frames in ONE transaction (one WAL fsync), each checked as InsertFrame
  // does, in order (a later frame of the batch sees the earlier ones). Either every row of the
  // batch is committed or, on error, none is. out[i] is the result of frames[i].
  virtual absl::StatusOr<std::vector<InsertFrameResult>> InsertFrames(
      const std::vector<StoredFrame>& frames) = 0;
  virtual absl::StatusOr<std::optional<StoredFrame>> GetFrame(const std::string& session_id,
                                                              int32_t index) = 0;
  // Frames with begin <= index < end, ascending.
  virtual absl::StatusOr<std::vector<StoredFrame>> ListFrames(const std::string& session_id,
                                                              int32_t begin, int32_t end) = 0;
  // Every blob key some frame row refers to under that session (for garbage collection).
  virtual absl::StatusOr<std::vector<std::string>> AllFrameBlobs() = 0;

  // Deletion (docs/operations.md, "Deleting, expiry and retention"), each one transaction:
  // DeleteSessionData removes the session's row and frame rows, the job `job_id` (and any other
  // job of the session) with its artifact rows, and records their blob folders in
  // pending_deletions; either id may name nothing (a job whose session is gone, a session
  // without a job). NOT_FOUND when neither exists. This is the one write to the jobs table
  // outside the job queue: the caller then tells the queue (JobQueue::Forget).
  virtual absl::StatusOr<DeletedData> DeleteSessionData(const std::string& session_id, const std::string& job_id) = 0;
  // Retention: removes the frame rows of a committed session (the session, its job and its
  // artifacts stay) and records the frames' folder. FAILED_PRECONDITION when not committed.
  virtual absl::StatusOr<DeletedData> DeleteFrameData(const std::string& session_id) = 0;
  // The blob folders recorded by deletions whose blobs may still be on disk, oldest first.
  virtual absl::StatusOr<std::vector<std::string>> PendingDeletions() = 0;
  // Drops the record of a folder once its blobs are gone.
  virtual absl::Status FinishDeletion(const std::string& prefix) = 0;
  // Uncommitted sessions whose last activity (creation or newest frame) is before `before_ms`,
  // oldest first (the expiry of abandoned uploads).
  virtual absl::StatusOr<std::vector<SessionRecord>> IdleUncommittedSessions(int64_t before_ms, int limit) = 0;
  // Committed sessions that still have frames and whose job finished (succeeded, failed or
  // canceled) before `before_ms` (the frame retention).
  virtual absl::StatusOr<std::vector<std::string>> SessionsWithFramesOfJobsFinishedBefore(int64_t before_ms,
                                                                                          int limit) = 0;

  // Artifacts (an upload of an existing name replaces it; the old blob key is returned). A job
  // that no longer exists (deleted during the upload) takes none: FAILED_PRECONDITION.
  virtual absl::StatusOr<std::optional<std::string>> PutArtifact(const ArtifactRecord& artifact) = 0;
  virtual absl::StatusOr<std::vector<ArtifactRecord>> ListArtifacts(const std::string& job_id) = 0;
  virtual absl::StatusOr<std::optional<ArtifactRecord>> GetArtifact(const std::string& job_id,
                                                                    const std::string& name) = 0;
  virtual absl::StatusOr<std::vector<std::string>> AllArtifactBlobs() = 0;
};

// The SQLite implementation over a migrated database (ServerMigrations()).
std::unique_ptr<MetadataStore> NewSqliteMetadataStore(SqliteDb* db, const Clock* clock);

}  // namespace rgbd::server

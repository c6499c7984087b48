// Frame ingest, the capture protocol's logic without the network: validate one frame against its
// session and the limits, then store it durably (blob fsync'ed + renamed, then the SQLite row).
// A frame is reported stored only when both are done; a refused frame leaves nothing behind.
//
// Checks, in order, each with its status code (docs/api.md lists them):
//   index outside [0, expected_frames)                       OUT_OF_RANGE
//   a timestamp not finite or outside [0, 1e10] seconds      INVALID_ARGUMENT
//   empty payload                                            INVALID_ARGUMENT
//   payload over IngestLimits::max_payload_bytes             RESOURCE_EXHAUSTED
//   XXH64 of a payload differs from the frame's checksum     DATA_LOSS
//   index already stored with other checksums                ALREADY_EXISTS (same: duplicate)
//   depth does not decode to the session's depth size        INVALID_ARGUMENT
//   colour does not decode to the session's colour size      INVALID_ARGUMENT
//   the token's stored bytes would pass max_bytes_per_token  RESOURCE_EXHAUSTED
//   session unknown / committed                              NOT_FOUND / FAILED_PRECONDITION
// (max_bytes_per_token counts the token's stored bytes plus the frames it has in flight, each
// held from Prepare() until Store() stored or refused it: a frame that would take the sum past
// the limit is refused, on one stream as across concurrent ones.)
//
// Thread safety: Ingest() may be called concurrently.
//
// Group commit: the rows of concurrent Ingest()/Store() calls (all streams) that reach the
// commit while another commit is in progress are committed together by one of the callers in
// one SQLite transaction (one WAL fsync; the db mutex is shared with the job queue); each caller
// returns once its own frame's blob and row are durable. Each blob is still written to a
// temporary file, fsync'ed, renamed and its directory fsync'ed by its own caller, in parallel.
#pragma once

#include <condition_variable>
#include <cstdint>
#include <deque>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <unordered_map>
#include <utility>

#include "absl/status/status.h"
#include "server/api/live_jobs.h"
#include "server/queue/job_queue.h"
#include "server/store/blob_store.h"
#include "server/store/metadata_store.h"

namespace rgbd::server {

struct IngestLimits {
  int64_t max_payload_bytes = 16 << 20;     // per colour or depth payload, bytes
  int32_t max_frames_per_session = 100'000; // the largest expected_frames a session may declare
  // Per token (issue 11; exceeding one is RESOURCE_EXHAUSTED naming the limit; 0 = no limit):
  int64_t max_sessions_per_token = 10'000;     // sessions a token may create
  int64_t max_bytes_per_token = int64_t{1} << 40;  // colour + depth payload bytes stored, all its sessions
  int32_t max_streams_per_token = 16;          // concurrent StreamFrames calls of one token
  int64_t idle_stream_timeout_ms = 60'000;     // a StreamFrames call with no frame for this long is cancelled
  // Group commit of the rows (see FrameIngestor); false: every frame its own SQLite transaction
  // (the former path, kept to measure against; equally durable).
  bool group_commit = true;
  bool Check(std::string* why) const;
};

// One incoming frame; the views must stay valid during Ingest().
struct FrameView {
  int32_t index = 0;
  double color_timestamp = 0.0;
  double depth_timestamp = 0.0;
  std::string_view color;
  std::string_view depth;
  uint64_t color_xxh64 = 0;
  uint64_t depth_xxh64 = 0;
};

enum class IngestOutcome { kStored, kDuplicate, kRejected };

struct IngestResult {
  IngestOutcome outcome = IngestOutcome::kRejected;
  absl::Status status;       // why, when rejected
  bool end_stream = false;   // the session no longer takes frames (unknown, committed)
};

// The largest frame timestamp, seconds: Unix time until the year 2286, or any clock that counts
// from the capture's start. Frames carry seconds on the sensor's clock (TUM: Unix time; layouts
// without timestamps: index / 30); the trajectories are written with them.
inline constexpr double kMaxFrameTimestampSeconds = 1e10;
// A frame timestamp the server stores: finite and in [0, kMaxFrameTimestampSeconds]. NaN reached
// SQLite as NULL before (refused there, as ALREADY_EXISTS with SQLite's own text, and with it
// every frame of the same group commit); Inf and -1e300 were stored and broke the trajectories.
bool ValidFrameTimestamp(double seconds);

// The job id of a session: deterministic, so commit and live start are idempotent.
std::string JobIdForSession(const std::string& session_id);

class FrameIngestor {
 public:
  FrameIngestor(MetadataStore* store, BlobStore* blobs, JobQueue* queue, IngestLimits limits)
      : store_(*store), blobs_(*blobs), queue_(*queue), limits_(limits) {}

  IngestResult Ingest(const SessionRecord& session, const FrameView& frame);

  // A frame's bytes counted against its token's max_bytes_per_token while it is in flight; given
  // back when destroyed unless Store() turned them into stored bytes. Move-only.
  class QuotaHold {
   public:
    QuotaHold() = default;
    QuotaHold(FrameIngestor* ingestor, int64_t owner, int64_t bytes)
        : ingestor_(ingestor), owner_(owner), bytes_(bytes) {}
    QuotaHold(QuotaHold&& other) noexcept { *this = std::move(other); }
    QuotaHold& operator=(QuotaHold&& other) noexcept;
    ~QuotaHold() { Release(false); }
    // The frame was stored: its bytes now count as the token's stored bytes.
    void Commit() { Release(true); }

   private:
    void Release(bool stored);
    FrameIngestor* ingestor_ = nullptr;
    int64_t owner_ = 0;
    int64_t bytes_ = 0;
  };

  // Ingest() in two steps, so a stream can validate its next frame while the previous one is
  // being stored: Prepare() runs every check (CPU: checksums, decodes) and, when the frame is to
  // be stored, copies it into `prepared` (which then owns the bytes; the view may go away).
  // It returns the final result for a refused or duplicate frame, nullopt when Store() must
  // follow. Store() writes the blob and commits the row (it re-checks the row, so a frame stored
  // meanwhile by another stream is still a duplicate or a conflict).
  struct PreparedFrame {
    StoredFrame record;
    std::string content;  // colour bytes then depth bytes
    QuotaHold hold;       // the frame's bytes against max_bytes_per_token until stored
  };
  std::optional<IngestResult> Prepare(const SessionRecord& session, const FrameView& frame,
                                      PreparedFrame* prepared);
  IngestResult Store(const SessionRecord& session, PreparedFrame prepared);
  const IngestLimits& limits() const { return limits_; }
  // Forgets the stored bytes remembered for `owner`, after a deletion freed some: the next frame
  // of that token reads them from the store again.
  void ForgetUsage(int64_t owner);
  // Live sessions: frame notifications for the follow streams and the workers' live progress.
  LiveJobs& live() { return live_; }

 private:
  struct PendingFrame {
    const StoredFrame* record = nullptr;
    absl::StatusOr<InsertFrameResult> result = absl::UnknownError("not committed");
    bool done = false;
  };
  static constexpr size_t kMaxGroup = 64;
  // A token's payload bytes: stored (read from the store once, then kept up to date here) and
  // held by frames in flight.
  struct OwnerBytes {
    bool known = false;  // `stored` was read from the store (and not forgotten since)
    int64_t stored = 0;
    int64_t held = 0;
    uint64_t generation = 0;  // bumped by ForgetUsage, so a read from before it is not kept
  };
  // Holds `bytes` more for `owner` when stored + held + bytes stays within max_bytes_per_token;
  // RESOURCE_EXHAUSTED naming the limit otherwise.
  absl::Status Hold(int64_t owner, int64_t bytes, int32_t index, QuotaHold* hold);
  void ReleaseHold(int64_t owner, int64_t bytes, bool stored);
  std::mutex usage_mutex_;
  std::unordered_map<int64_t, OwnerBytes> bytes_by_owner_;  // guarded by usage_mutex_
  // Commits the row, batched with concurrent callers (the blob is already durable).
  absl::StatusOr<InsertFrameResult> CommitFrame(const StoredFrame& record);

  MetadataStore& store_;
  BlobStore& blobs_;
  JobQueue& queue_;
  IngestLimits limits_;
  std::mutex group_mutex_;
  std::condition_variable group_done_;
  std::deque<PendingFrame*> pending_;  // guarded by group_mutex_
  bool committing_ = false;            // guarded by group_mutex_: a caller is committing a group
  LiveJobs live_;
};

// Splits a stored frame blob into its colour and depth payloads.
struct FramePayloads {
  std::string color;
  std::string depth;
};
absl::StatusOr<FramePayloads> ReadFramePayloads(BlobStore& blobs, const StoredFrame& frame);

}  // namespace rgbd::server

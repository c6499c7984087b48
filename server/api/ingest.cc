#include "server/api/ingest.h"

#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "common/codec/frame_codec.h"
#include "common/util/status_macros.h"
#include "server/api/metrics.h"

namespace rgbd::server {

bool IngestLimits::Check(std::string* why) const {
  if (max_payload_bytes < 1024) {
    *why = "max_payload_bytes must be >= 1024";
    return false;
  }
  if (max_frames_per_session < 1) {
    *why = "max_frames_per_session must be >= 1";
    return false;
  }
  if (max_sessions_per_token < 0 || max_bytes_per_token < 0 || max_streams_per_token < 0 ||
      idle_stream_timeout_ms < 0) {
    *why = "the per-token limits and idle_stream_timeout_ms must be >= 0 (0 = none)";
    return false;
  }
  return true;
}

bool ValidFrameTimestamp(double seconds) {
  // Written so that NaN fails too (every comparison with NaN is false).
  return seconds >= 0.0 && seconds <= kMaxFrameTimestampSeconds;
}

std::string JobIdForSession(const std::string& session_id) {
  return absl::StrCat("j", session_id.size() > 1 ? session_id.substr(1) : session_id);
}

namespace {

IngestResult Rejected(absl::Status status, bool end_stream = false) {
  IngestResult r;
  r.outcome = IngestOutcome::kRejected;
  r.status = std::move(status);
  r.end_stream = end_stream;
  return r;
}

IngestResult Outcome(IngestOutcome outcome) {
  IngestResult r;
  r.outcome = outcome;
  return r;
}

bool SameChecksums(const StoredFrame& stored, const FrameView& frame) {
  return stored.color_xxh64 == frame.color_xxh64 && stored.depth_xxh64 == frame.depth_xxh64 &&
         stored.color_size == static_cast<int64_t>(frame.color.size()) &&
         stored.depth_size == static_cast<int64_t>(frame.depth.size());
}

}  // namespace

IngestResult FrameIngestor::Ingest(const SessionRecord& session, const FrameView& frame) {
  PreparedFrame prepared;
  if (auto done = Prepare(session, frame, &prepared)) return *std::move(done);
  return Store(session, std::move(prepared));
}

std::optional<IngestResult> FrameIngestor::Prepare(const SessionRecord& session,
                                                   const FrameView& frame,
                                                   PreparedFrame* prepared) {
  if (frame.index < 0 || frame.index >= session.expected_frames) {
    return Rejected(absl::OutOfRangeError(absl::StrCat(
        "frame index ", frame.index, " outside [0, ", session.expected_frames, ")")));
  }
  for (const auto& [name, seconds] : {std::pair<const char*, double>{"color_timestamp", frame.color_timestamp},
                                      {"depth_timestamp", frame.depth_timestamp}}) {
    if (!ValidFrameTimestamp(seconds)) {
      return Rejected(
          absl::InvalidArgumentError(absl::StrCat("frame ", frame.index, ": ", name, " ", seconds,
                                                  " is not a time in [0, ", kMaxFrameTimestampSeconds, "] seconds")));
    }
  }
  if (frame.color.empty() || frame.depth.empty()) {
    return Rejected(absl::InvalidArgumentError(
        absl::StrCat("frame ", frame.index, ": empty ", frame.color.empty() ? "colour" : "depth",
                     " payload")));
  }
  for (const auto& [name, payload] :
       {std::pair<const char*, std::string_view>{"colour", frame.color}, {"depth", frame.depth}}) {
    if (static_cast<int64_t>(payload.size()) > limits_.max_payload_bytes) {
      return Rejected(absl::ResourceExhaustedError(
          absl::StrCat("frame ", frame.index, ": ", name, " payload of ", payload.size(),
                       " bytes exceeds max_payload_bytes ", limits_.max_payload_bytes)));
    }
  }
  if (limits_.max_bytes_per_token > 0) {
    // Held until Store() is done with the frame (or `prepared` is dropped on a refusal below), so
    // the next frame of the stream, prepared while this one is stored, counts it.
    const int64_t size = static_cast<int64_t>(frame.color.size() + frame.depth.size());
    absl::Status held = Hold(session.owner, size, frame.index, &prepared->hold);
    if (!held.ok()) return Rejected(std::move(held));
  }
  if (codec::Xxh64(frame.color) != frame.color_xxh64) {
    return Rejected(absl::DataLossError(
        absl::StrCat("frame ", frame.index, ": colour xxh64 mismatch (payload damaged in transit)")));
  }
  if (codec::Xxh64(frame.depth) != frame.depth_xxh64) {
    return Rejected(absl::DataLossError(
        absl::StrCat("frame ", frame.index, ": depth xxh64 mismatch (payload damaged in transit)")));
  }
  // A resend is answered without decoding it again.
  auto existing = store_.GetFrame(session.id, frame.index);
  if (!existing.ok()) return Rejected(existing.status());
  if (existing->has_value()) {
    if (SameChecksums(**existing, frame)) return Outcome(IngestOutcome::kDuplicate);
    return Rejected(absl::AlreadyExistsError(absl::StrCat(
        "frame ", frame.index, " is already stored with different checksums")));
  }
  {
    // Decoding is bounded by the session's image size (no decompression bombs).
    thread_local std::vector<uint16_t> depth_pixels;
    absl::Status depth_ok =
        codec::DecodeDepth(static_cast<codec::DepthCodec>(session.depth_codec), frame.depth,
                           session.depth_width, session.depth_height, &depth_pixels);
    if (!depth_ok.ok()) {
      return Rejected(absl::InvalidArgumentError(absl::StrCat(
          "frame ", frame.index, ": depth does not decode to ", session.depth_width, "x",
          session.depth_height, ": ", depth_ok.message())));
    }
    auto color_ok = codec::ValidateColor(static_cast<codec::ColorCodec>(session.color_codec),
                                         frame.color, session.color_width, session.color_height);
    if (!color_ok.ok()) {
      return Rejected(absl::InvalidArgumentError(absl::StrCat(
          "frame ", frame.index, ": colour does not decode to ", session.color_width, "x",
          session.color_height, ": ", color_ok.status().message())));
    }
  }
  // Content-addressed name: concurrent resends of the same frame write the same file.
  std::string key = absl::StrFormat("frames/%s/%06d-%016x%016x.bin", session.id, frame.index,
                                    frame.color_xxh64, frame.depth_xxh64);
  prepared->content.clear();
  prepared->content.reserve(frame.color.size() + frame.depth.size());
  prepared->content.append(frame.color);
  prepared->content.append(frame.depth);
  StoredFrame& record = prepared->record;
  record.session_id = session.id;
  record.index = frame.index;
  record.color_timestamp = frame.color_timestamp;
  record.depth_timestamp = frame.depth_timestamp;
  record.color_xxh64 = frame.color_xxh64;
  record.depth_xxh64 = frame.depth_xxh64;
  record.color_size = static_cast<int64_t>(frame.color.size());
  record.depth_size = static_cast<int64_t>(frame.depth.size());
  record.blob = key;
  return std::nullopt;
}

IngestResult FrameIngestor::Store(const SessionRecord& session, PreparedFrame prepared) {
  const StoredFrame& record = prepared.record;
  const std::string& key = record.blob;
  {
    // The directory fsync stays with each caller, in parallel: one stream has one frame in
    // Store() at a time, so a group holds frames of different session directories, and syncing
    // those one after another in the group's leader was measured slower (213 vs 237 frames/s).
    // A failed Put (disk full, unwritable) leaves no committed file behind, and the key may be
    // another stream's acknowledged frame (content-addressed): never delete it here.
    absl::Status put = blobs_.Put(key, prepared.content);
    if (!put.ok()) return Rejected(put);
  }
  auto inserted = limits_.group_commit ? CommitFrame(record) : store_.InsertFrame(record);
  if (!inserted.ok()) {
    // The database refused the row (e.g. its disk is full): the blob goes unless a row (another
    // stream's copy of this frame) refers to it; when that cannot be read, recovery at the next
    // start removes it if unreferenced.
    auto row = store_.GetFrame(session.id, record.index);
    if (row.ok() && (!row->has_value() || (*row)->blob != key)) (void)blobs_.Delete(key);
    return Rejected(inserted.status());
  }
  switch (*inserted) {
    case InsertFrameResult::kStored:
      break;
    case InsertFrameResult::kDuplicate:
      return Outcome(IngestOutcome::kDuplicate);  // same key, same bytes: keep the file
    case InsertFrameResult::kConflict:
      (void)blobs_.Delete(key);
      return Rejected(absl::AlreadyExistsError(absl::StrCat(
          "frame ", record.index, " is already stored with different checksums")));
    case InsertFrameResult::kUnknownSession:
      (void)blobs_.Delete(key);
      return Rejected(absl::NotFoundError(absl::StrCat("no session ", session.id)), true);
    case InsertFrameResult::kCommitted:
      (void)blobs_.Delete(key);
      return Rejected(absl::FailedPreconditionError(
                          absl::StrCat("session ", session.id, " is committed")),
                      true);
  }
  prepared.hold.Commit();
  ServerCounters& counters = GlobalServerCounters();  // GET /metrics
  counters.upload_frames.fetch_add(1, std::memory_order_relaxed);
  counters.upload_bytes.fetch_add(record.color_size + record.depth_size, std::memory_order_relaxed);
  if (session.live) {
    // A live session's job starts with its first frame (once per server process: Enqueue is
    // idempotent, but two SQLite writes per frame would slow the stream down).
    if (session.job_id.empty() && live_.MarkStarted(session.id)) {
      std::string job_id = JobIdForSession(session.id);
      auto job = queue_.Enqueue({job_id, session.id, session.owner, session.name, 0});
      if (job.ok()) (void)store_.SetSessionJob(session.id, job_id);
    }
    live_.Changed();  // wakes the worker following this session
  }
  return Outcome(IngestOutcome::kStored);
}

FrameIngestor::QuotaHold& FrameIngestor::QuotaHold::operator=(QuotaHold&& other) noexcept {
  if (this != &other) {
    Release(false);
    ingestor_ = std::exchange(other.ingestor_, nullptr);
    owner_ = other.owner_;
    bytes_ = other.bytes_;
  }
  return *this;
}

void FrameIngestor::QuotaHold::Release(bool stored) {
  if (ingestor_ != nullptr) ingestor_->ReleaseHold(owner_, bytes_, stored);
  ingestor_ = nullptr;
}

absl::Status FrameIngestor::Hold(int64_t owner, int64_t bytes, int32_t index, QuotaHold* hold) {
  uint64_t generation = 0;
  bool known = false;
  {
    std::lock_guard lock(usage_mutex_);
    OwnerBytes& usage = bytes_by_owner_[owner];
    known = usage.known;
    generation = usage.generation;
  }
  int64_t from_store = 0;
  if (!known) {
    ASSIGN_OR_RETURN(OwnerUsage usage, store_.UsageOf(owner));
    from_store = usage.bytes;
  }
  {
    std::lock_guard lock(usage_mutex_);
    OwnerBytes& usage = bytes_by_owner_[owner];
    if (!usage.known && usage.generation == generation) {
      // Frames stored meanwhile by this process are in the store's figure already.
      usage.known = true;
      usage.stored = from_store;
    } else if (!usage.known) {
      usage.stored = from_store;  // forgotten again meanwhile: use this read, re-read next time
    }
    if (usage.stored + usage.held + bytes > limits_.max_bytes_per_token) {
      return absl::ResourceExhaustedError(absl::StrCat(
          "frame ", index, ": the token has stored ", usage.stored, " bytes and ", usage.held,
          " in flight; this frame's ", bytes, " would exceed max_bytes_per_token ", limits_.max_bytes_per_token));
    }
    usage.held += bytes;
  }
  // Outside the lock: replacing a hold releases the previous one, which takes the lock.
  *hold = QuotaHold(this, owner, bytes);
  return absl::OkStatus();
}

void FrameIngestor::ReleaseHold(int64_t owner, int64_t bytes, bool stored) {
  std::lock_guard lock(usage_mutex_);
  OwnerBytes& usage = bytes_by_owner_[owner];
  usage.held -= bytes;
  // Not known: the next read from the store includes the frame.
  if (stored && usage.known) usage.stored += bytes;
}

void FrameIngestor::ForgetUsage(int64_t owner) {
  std::lock_guard lock(usage_mutex_);
  OwnerBytes& usage = bytes_by_owner_[owner];
  usage.known = false;
  usage.stored = 0;
  ++usage.generation;
}

absl::StatusOr<InsertFrameResult> FrameIngestor::CommitFrame(const StoredFrame& record) {
  PendingFrame self;
  self.record = &record;
  std::unique_lock lock(group_mutex_);
  pending_.push_back(&self);
  while (!self.done) {
    if (committing_) {
      group_done_.wait(lock);
      continue;
    }
    // Lead one group: everything pending now (our own frame included, or an earlier one).
    committing_ = true;
    std::vector<PendingFrame*> group;
    while (!pending_.empty() && group.size() < kMaxGroup) {
      group.push_back(pending_.front());
      pending_.pop_front();
    }
    lock.unlock();
    std::vector<StoredFrame> records;
    records.reserve(group.size());
    for (PendingFrame* p : group) records.push_back(*p->record);
    absl::StatusOr<std::vector<InsertFrameResult>> results = store_.InsertFrames(records);
    lock.lock();
    for (size_t i = 0; i < group.size(); ++i) {
      if (results.ok()) {
        group[i]->result = (*results)[i];
      } else {
        group[i]->result = results.status();
      }
      group[i]->done = true;
    }
    committing_ = false;
    group_done_.notify_all();
  }
  return std::move(self.result);
}

absl::StatusOr<FramePayloads> ReadFramePayloads(BlobStore& blobs, const StoredFrame& frame) {
  ASSIGN_OR_RETURN(std::string content, blobs.Read(frame.blob));
  if (static_cast<int64_t>(content.size()) != frame.color_size + frame.depth_size) {
    return absl::DataLossError(absl::StrCat("frame blob ", frame.blob, " has ", content.size(),
                                            " bytes, expected ",
                                            frame.color_size + frame.depth_size));
  }
  FramePayloads out;
  out.depth = content.substr(static_cast<size_t>(frame.color_size));
  content.resize(static_cast<size_t>(frame.color_size));
  out.color = std::move(content);
  return out;
}

}  // namespace rgbd::server

#include "server/api/services.h"

#include <xxhash.h>

#include <chrono>
#include <condition_variable>
#include <future>
#include <map>
#include <mutex>
#include <set>
#include <thread>

#include <spdlog/spdlog.h>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "server/api/convert.h"
#include "server/api/lifecycle.h"

namespace rgbd::server {
namespace {

#define RGBD_GRPC_RETURN_IF_ERROR(expr)          \
  do {                                           \
    const ::absl::Status rgbd_st_ = (expr);      \
    if (!rgbd_st_.ok()) return ToGrpc(rgbd_st_); \
  } while (0)

#define RGBD_GRPC_ASSIGN_OR_RETURN(lhs, expr) \
  RGBD_GRPC_ASSIGN_OR_RETURN_IMPL(RGBD_CONCAT_G(rgbd_gso_, __LINE__), lhs, expr)
#define RGBD_CONCAT_G_INNER(a, b) a##b
#define RGBD_CONCAT_G(a, b) RGBD_CONCAT_G_INNER(a, b)
#define RGBD_GRPC_ASSIGN_OR_RETURN_IMPL(tmp, lhs, expr) \
  auto tmp = (expr);                                    \
  if (!tmp.ok()) return ToGrpc(tmp.status());           \
  lhs = std::move(tmp).value()

grpc::Status NotFound(const std::string& what, const std::string& id) {
  return grpc::Status(grpc::StatusCode::NOT_FOUND, absl::StrCat("no ", what, " ", id));
}

int ClampLimit(int limit) { return limit <= 0 ? 100 : std::min(limit, 1000); }

// The session of `id` when the caller may see it; NOT_FOUND otherwise (never its existence).
absl::StatusOr<SessionRecord> VisibleSession(const ServiceDeps& deps, const Principal& who,
                                             const std::string& id) {
  auto s = deps.store->GetSession(id);
  if (!s.ok()) return s.status();
  if (!s->has_value() || !who.CanSee((*s)->owner)) {
    return absl::NotFoundError(absl::StrCat("no session ", id));
  }
  return **s;
}

absl::StatusOr<JobRecord> VisibleJob(const ServiceDeps& deps, const Principal& who,
                                     const std::string& id) {
  auto j = deps.queue->Get(id);
  if (!j.ok()) return j.status();
  if (!j->has_value() || !who.CanSee((*j)->owner)) {
    return absl::NotFoundError(absl::StrCat("no job ", id));
  }
  return **j;
}

bool Draining(const ServiceDeps& deps) { return deps.draining && deps.draining->load(); }

v1::DeleteResponse DeleteProto(const Deletion& deletion) {
  v1::DeleteResponse out;
  out.set_session_id(deletion.data.session_id);
  out.set_job_id(deletion.data.job_id);
  out.set_frames(deletion.data.frames);
  out.set_bytes(deletion.data.bytes);
  out.set_artifacts(deletion.data.artifacts);
  out.set_canceled(deletion.canceled);
  out.set_blobs_pending(deletion.blobs_pending);
  return out;
}

absl::StatusOr<SessionCounts> Counts(const ServiceDeps& deps, const std::string& id) {
  return deps.store->CountFrames(id);
}

// The rgbd.v1.Job of a record, with a live job's newest LiveProgress (live_jobs.h).
v1::Job JobProto(const ServiceDeps& deps, const JobRecord& job) {
  v1::Job out = ToProto(job);
  if (auto live = deps.ingestor->live().Progress(job.id)) *out.mutable_live() = *std::move(live);
  return out;
}

}  // namespace

std::string ContentTypeFor(const std::string& name) {
  if (absl::EndsWith(name, ".json")) return "application/json";
  if (absl::EndsWith(name, ".txt")) return "text/plain; charset=utf-8";
  if (absl::EndsWith(name, ".ply")) return "application/x-ply";
  if (absl::EndsWith(name, ".drc")) return "application/x-draco";
  if (absl::EndsWith(name, ".png")) return "image/png";
  if (absl::EndsWith(name, ".jpg") || absl::EndsWith(name, ".jpeg")) return "image/jpeg";
  if (absl::EndsWith(name, ".html")) return "text/html; charset=utf-8";
  return "application/octet-stream";
}

bool ValidArtifactName(const std::string& name) {
  if (name.empty() || name.size() > 128 || name[0] == '.') return false;
  for (char c : name) {
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '_' || c == '-')) {
      return false;
    }
  }
  return true;
}

absl::StatusOr<Principal> Caller(const ServiceDeps& deps, grpc::ServerContext* context) {
  const auto& md = context->client_metadata();
  auto it = md.find("authorization");
  if (it == md.end()) return deps.auth->Authenticate("");
  return deps.auth->Authenticate(std::string_view(it->second.data(), it->second.size()));
}

// ---------------------------------------------------------------------------------------------
// Capture

// Counts each token's open StreamFrames calls (max_streams_per_token) and cancels a call whose
// handler has waited in Read() for a frame longer than idle_stream_timeout_ms: a client that
// opens streams and goes silent must not hold server threads and slots forever. One thread for
// all streams; TryCancel is called under the registry mutex, and a stream leaves the registry
// (under the same mutex) before its handler returns, so no context is used after its call.
class StreamGuard {
 public:
  StreamGuard(int32_t max_per_token, int64_t idle_timeout_ms)
      : max_per_token_(max_per_token), idle_timeout_ms_(idle_timeout_ms) {
    if (idle_timeout_ms_ > 0) thread_ = std::thread([this] { Loop(); });
  }
  ~StreamGuard() {
    {
      std::lock_guard lock(mutex_);
      stop_ = true;
    }
    cv_.notify_all();
    if (thread_.joinable()) thread_.join();
  }

  struct Slot {
    grpc::ServerContext* context = nullptr;
    int64_t owner = 0;
    std::atomic<int64_t> reading_since_ms{0};  // steady ms when the handler entered Read(); 0: not reading
  };

  // Takes a stream slot of `owner`; RESOURCE_EXHAUSTED when it has max_per_token open.
  absl::Status Enter(Slot* slot) {
    std::lock_guard lock(mutex_);
    int& open = open_[slot->owner];
    if (max_per_token_ > 0 && open >= max_per_token_) {
      return absl::ResourceExhaustedError(absl::StrCat(
          "the token has ", open, " open frame streams: max_streams_per_token ", max_per_token_));
    }
    ++open;
    slots_.insert(slot);
    return absl::OkStatus();
  }
  void Leave(Slot* slot) {
    std::lock_guard lock(mutex_);
    slots_.erase(slot);
    if (--open_[slot->owner] <= 0) open_.erase(slot->owner);
  }
  static int64_t NowMs() {
    return std::chrono::duration_cast<std::chrono::milliseconds>(
               std::chrono::steady_clock::now().time_since_epoch())
        .count();
  }
  int64_t idle_timeout_ms() const { return idle_timeout_ms_; }

 private:
  void Loop() {
    const auto period = std::chrono::milliseconds(std::clamp<int64_t>(idle_timeout_ms_ / 4, 10, 1000));
    std::unique_lock lock(mutex_);
    while (!stop_) {
      cv_.wait_for(lock, period, [&] { return stop_; });
      const int64_t now = NowMs();
      for (Slot* slot : slots_) {
        const int64_t since = slot->reading_since_ms.load();
        if (since > 0 && now - since > idle_timeout_ms_) {
          slot->reading_since_ms = 0;
          slot->context->TryCancel();
        }
      }
    }
  }

  const int32_t max_per_token_;
  const int64_t idle_timeout_ms_;
  std::mutex mutex_;
  std::condition_variable cv_;
  bool stop_ = false;
  std::map<int64_t, int> open_;
  std::set<Slot*> slots_;
  std::thread thread_;
};

CaptureService::CaptureService(ServiceDeps deps)
    : deps_(deps),
      guard_(std::make_unique<StreamGuard>(deps.ingestor->limits().max_streams_per_token,
                                           deps.ingestor->limits().idle_stream_timeout_ms)) {}

CaptureService::~CaptureService() = default;

grpc::Status CaptureService::CreateSession(grpc::ServerContext* context,
                                           const v1::CreateSessionRequest* request,
                                           v1::Session* response) {
  RGBD_GRPC_ASSIGN_OR_RETURN(Principal who, Caller(deps_, context));
  RGBD_GRPC_RETURN_IF_ERROR(RequireRole(who, {Role::kClient, Role::kAdmin}));
  if (Draining(deps_)) return grpc::Status(grpc::StatusCode::UNAVAILABLE, "server is draining");
  RGBD_GRPC_ASSIGN_OR_RETURN(
      SessionRecord s,
      SessionFromProto(*request, deps_.ingestor->limits().max_frames_per_session, who.token_id));
  RGBD_GRPC_ASSIGN_OR_RETURN(
      auto created,
      deps_.store->CreateSession(s, deps_.ingestor->limits().max_sessions_per_token));
  RGBD_GRPC_ASSIGN_OR_RETURN(auto counts, Counts(deps_, created.session.id));
  *response = ToProto(created.session, counts);
  if (created.created) {
    spdlog::info("session {} created by {} ({} frames, {}x{})", s.id, who.name, s.expected_frames,
                 s.color_width, s.color_height);
  }
  return grpc::Status::OK;
}

grpc::Status CaptureService::StreamFrames(grpc::ServerContext* context,
                                          grpc::ServerReaderWriter<v1::FrameAck, v1::Frame>* stream) {
  RGBD_GRPC_ASSIGN_OR_RETURN(Principal who, Caller(deps_, context));
  RGBD_GRPC_RETURN_IF_ERROR(RequireRole(who, {Role::kClient, Role::kAdmin}));
  StreamGuard::Slot slot;
  slot.context = context;
  slot.owner = who.token_id;
  RGBD_GRPC_RETURN_IF_ERROR(guard_->Enter(&slot));
  struct LeaveOnReturn {
    StreamGuard& guard;
    StreamGuard::Slot* slot;
    ~LeaveOnReturn() { guard.Leave(slot); }
  } leave{*guard_, &slot};
  auto read = [&](v1::Frame* f) {
    slot.reading_since_ms = StreamGuard::NowMs();
    const bool got = stream->Read(f);
    slot.reading_since_ms = 0;
    return got;
  };
  std::optional<SessionRecord> session;
  // Two frames in memory at most: the one being validated (the message just read) and the one
  // being stored in the background, so decoding overlaps the fsyncs of the previous frame.
  // Acks still go out in order, each after its frame is durable.
  v1::Frame frame;
  // The previous frame's Store() and its ack, when one is running; false: stop reading.
  std::future<bool> storing;
  // Sends the ack of `result`; false: stop reading (an error ends the stream, or the client left).
  grpc::Status end;
  auto send = [&](int32_t index, const IngestResult& result) {
    v1::FrameAck ack;
    ack.set_index(index);
    switch (result.outcome) {
      case IngestOutcome::kStored: ack.set_result(v1::FrameAck::RESULT_STORED); break;
      case IngestOutcome::kDuplicate: ack.set_result(v1::FrameAck::RESULT_DUPLICATE); break;
      case IngestOutcome::kRejected:
        ack.set_result(v1::FrameAck::RESULT_REJECTED);
        ack.set_code(static_cast<int>(result.status.code()));
        ack.set_message(std::string(result.status.message()));
        break;
    }
    if (result.end_stream) {
      end = ToGrpc(result.status);
      return false;
    }
    return stream->Write(ack);
  };
  // Waits for the background store (which has sent its ack) before this thread writes again:
  // acks stay in order and only one thread writes at a time.
  auto finish_storing = [&] { return !storing.valid() || storing.get(); };
  while (read(&frame)) {
    // A token revoked while its stream is open stops it too, within token_cache_ms (the valid
    // token's cached lookup): the frame in flight is finished, nothing after it is stored.
    if (absl::StatusOr<Principal> still = Caller(deps_, context); !still.ok()) {
      if (!finish_storing()) return end;
      return ToGrpc(still.status());
    }
    if (!session || (!frame.session_id().empty() && frame.session_id() != session->id)) {
      if (session) {
        if (!finish_storing()) return end;
        return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                            "one stream carries the frames of one session");
      }
      if (frame.session_id().empty()) {
        return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                            "the first frame of a stream must name its session_id");
      }
      RGBD_GRPC_ASSIGN_OR_RETURN(session, VisibleSession(deps_, who, frame.session_id()));
      if (session->committed) {
        return grpc::Status(grpc::StatusCode::FAILED_PRECONDITION,
                            absl::StrCat("session ", session->id, " is committed"));
      }
    }
    if (Draining(deps_)) {
      (void)finish_storing();
      return grpc::Status(grpc::StatusCode::UNAVAILABLE, "server is draining; resend later");
    }
    FrameView view;
    view.index = frame.index();
    view.color_timestamp = frame.color_timestamp();
    view.depth_timestamp = frame.depth_timestamp();
    view.color = std::string_view(frame.color().data(), frame.color().size());
    view.depth = std::string_view(frame.depth().data(), frame.depth().size());
    view.color_xxh64 = frame.color_xxh64();
    view.depth_xxh64 = frame.depth_xxh64();
    FrameIngestor::PreparedFrame prepared;
    std::optional<IngestResult> done = deps_.ingestor->Prepare(*session, view, &prepared);
    if (!finish_storing()) return end;
    if (done) {
      if (!send(frame.index(), *done)) return end;
      continue;
    }
    // The stored frame is acknowledged by the storing thread as soon as it is durable, not when
    // the next frame or the half-close arrives: this thread may wait in Read() for as long as
    // the client pauses, and a client with a window of one sends nothing before that ack.
    // (gRPC allows one Write() concurrent with this thread's Read().)
    storing = std::async(std::launch::async,
                         [this, &session, &send, index = frame.index(), p = std::move(prepared)]() mutable {
                           return send(index, deps_.ingestor->Store(*session, std::move(p)));
                         });
  }
  if (!finish_storing()) return end;
  return grpc::Status::OK;
}

grpc::Status CaptureService::GetSession(grpc::ServerContext* context,
                                        const v1::GetSessionRequest* request,
                                        v1::SessionStatus* response) {
  RGBD_GRPC_ASSIGN_OR_RETURN(Principal who, Caller(deps_, context));
  RGBD_GRPC_RETURN_IF_ERROR(RequireRole(who, {Role::kClient, Role::kAdmin}));
  RGBD_GRPC_ASSIGN_OR_RETURN(auto session, VisibleSession(deps_, who, request->session_id()));
  RGBD_GRPC_ASSIGN_OR_RETURN(auto frames,
                             deps_.store->ListFrames(session.id, 0, session.expected_frames));
  SessionCounts counts;
  std::vector<int32_t> indices;
  indices.reserve(frames.size());
  for (const auto& f : frames) {
    indices.push_back(f.index);
    ++counts.frames;
    counts.bytes += f.color_size + f.depth_size;
  }
  *response->mutable_session() = ToProto(session, counts);
  for (const auto& r : ToRanges(indices)) *response->add_stored() = r;
  return grpc::Status::OK;
}

grpc::Status CaptureService::CommitSession(grpc::ServerContext* context,
                                           const v1::CommitSessionRequest* request,
                                           v1::CommitSessionResponse* response) {
  RGBD_GRPC_ASSIGN_OR_RETURN(Principal who, Caller(deps_, context));
  RGBD_GRPC_RETURN_IF_ERROR(RequireRole(who, {Role::kClient, Role::kAdmin}));
  RGBD_GRPC_ASSIGN_OR_RETURN(auto session, VisibleSession(deps_, who, request->session_id()));
  RGBD_GRPC_ASSIGN_OR_RETURN(auto counts, Counts(deps_, session.id));
  if (counts.frames == 0) {
    return grpc::Status(grpc::StatusCode::FAILED_PRECONDITION,
                        absl::StrCat("session ", session.id, " has no frames to commit"));
  }
  // Committed first (no more frames), then the job; both idempotent, so a retry after a crash
  // between them completes the commit.
  RGBD_GRPC_ASSIGN_OR_RETURN(std::string job_id,
                             deps_.store->CommitSession(session.id, JobIdForSession(session.id)));
  RGBD_GRPC_ASSIGN_OR_RETURN(
      auto job, deps_.queue->Enqueue({job_id, session.id, session.owner, session.name, counts.frames}));
  if (job.frames != counts.frames) RGBD_GRPC_RETURN_IF_ERROR(deps_.queue->SetFrames(job_id, counts.frames));
  if (session.live) deps_.ingestor->live().Changed();  // the following worker learns of the commit
  spdlog::info("session {} committed: job {} with {} frames", session.id, job_id, counts.frames);
  response->set_job_id(job_id);
  return grpc::Status::OK;
}

grpc::Status CaptureService::ListSessions(grpc::ServerContext* context,
                                          const v1::ListSessionsRequest* request,
                                          v1::ListSessionsResponse* response) {
  RGBD_GRPC_ASSIGN_OR_RETURN(Principal who, Caller(deps_, context));
  RGBD_GRPC_RETURN_IF_ERROR(RequireRole(who, {Role::kClient, Role::kAdmin}));
  RGBD_GRPC_ASSIGN_OR_RETURN(auto sessions,
                             deps_.store->ListSessions(who.owner_filter(), ClampLimit(request->limit())));
  for (const auto& s : sessions) {
    RGBD_GRPC_ASSIGN_OR_RETURN(auto counts, Counts(deps_, s.id));
    *response->add_sessions() = ToProto(s, counts);
  }
  return grpc::Status::OK;
}

grpc::Status CaptureService::DeleteSession(grpc::ServerContext* context, const v1::DeleteSessionRequest* request,
                                           v1::DeleteResponse* response) {
  RGBD_GRPC_ASSIGN_OR_RETURN(Principal who, Caller(deps_, context));
  RGBD_GRPC_ASSIGN_OR_RETURN(Deletion deleted, server::DeleteSession(deps_, who, request->session_id()));
  *response = DeleteProto(deleted);
  return grpc::Status::OK;
}

// ---------------------------------------------------------------------------------------------
// Jobs

grpc::Status JobsService::GetJob(grpc::ServerContext* context, const v1::GetJobRequest* request,
                                 v1::Job* response) {
  RGBD_GRPC_ASSIGN_OR_RETURN(Principal who, Caller(deps_, context));
  RGBD_GRPC_RETURN_IF_ERROR(RequireRole(who, {Role::kClient, Role::kAdmin}));
  RGBD_GRPC_ASSIGN_OR_RETURN(auto job, VisibleJob(deps_, who, request->job_id()));
  *response = JobProto(deps_, job);
  return grpc::Status::OK;
}

grpc::Status JobsService::ListJobs(grpc::ServerContext* context, const v1::ListJobsRequest* request,
                                   v1::ListJobsResponse* response) {
  RGBD_GRPC_ASSIGN_OR_RETURN(Principal who, Caller(deps_, context));
  RGBD_GRPC_RETURN_IF_ERROR(RequireRole(who, {Role::kClient, Role::kAdmin}));
  std::optional<JobState> state;
  if (request->state() != v1::JOB_STATE_UNSPECIFIED) {
    state = static_cast<JobState>(static_cast<int>(request->state()));
  }
  RGBD_GRPC_ASSIGN_OR_RETURN(auto jobs,
                             deps_.queue->List(who.owner_filter(), state, ClampLimit(request->limit())));
  for (const auto& j : jobs) *response->add_jobs() = JobProto(deps_, j);
  return grpc::Status::OK;
}

grpc::Status JobsService::CancelJob(grpc::ServerContext* context,
                                    const v1::CancelJobRequest* request, v1::Job* response) {
  RGBD_GRPC_ASSIGN_OR_RETURN(Principal who, Caller(deps_, context));
  RGBD_GRPC_RETURN_IF_ERROR(RequireRole(who, {Role::kClient, Role::kAdmin}));
  RGBD_GRPC_ASSIGN_OR_RETURN(auto job, VisibleJob(deps_, who, request->job_id()));
  RGBD_GRPC_ASSIGN_OR_RETURN(auto canceled, deps_.queue->Cancel(job.id));
  spdlog::info("job {} cancel by {}: now {}", job.id, who.name, JobStateName(canceled.state));
  *response = ToProto(canceled);
  return grpc::Status::OK;
}

grpc::Status JobsService::WatchJob(grpc::ServerContext* context, const v1::WatchJobRequest* request,
                                   grpc::ServerWriter<v1::Job>* writer) {
  RGBD_GRPC_ASSIGN_OR_RETURN(Principal who, Caller(deps_, context));
  RGBD_GRPC_RETURN_IF_ERROR(RequireRole(who, {Role::kClient, Role::kAdmin}));
  RGBD_GRPC_ASSIGN_OR_RETURN(auto job, VisibleJob(deps_, who, request->job_id()));
  std::string last_sent;
  while (true) {
    uint64_t version = deps_.queue->version();
    v1::Job proto = JobProto(deps_, job);
    std::string bytes = proto.SerializeAsString();
    if (bytes != last_sent) {
      if (!writer->Write(proto)) return grpc::Status::OK;
      last_sent = std::move(bytes);
    }
    if (IsTerminal(job.state)) return grpc::Status::OK;
    if (context->IsCancelled()) return grpc::Status(grpc::StatusCode::CANCELLED, "watch canceled");
    if (Draining(deps_)) return grpc::Status(grpc::StatusCode::UNAVAILABLE, "server is draining");
    deps_.queue->WaitForChange(version, 1000);
    RGBD_GRPC_ASSIGN_OR_RETURN(job, VisibleJob(deps_, who, request->job_id()));
  }
}

grpc::Status JobsService::ListArtifacts(grpc::ServerContext* context,
                                        const v1::ListArtifactsRequest* request,
                                        v1::ListArtifactsResponse* response) {
  RGBD_GRPC_ASSIGN_OR_RETURN(Principal who, Caller(deps_, context));
  RGBD_GRPC_RETURN_IF_ERROR(RequireRole(who, {Role::kClient, Role::kAdmin}));
  RGBD_GRPC_ASSIGN_OR_RETURN(auto job, VisibleJob(deps_, who, request->job_id()));
  RGBD_GRPC_ASSIGN_OR_RETURN(auto artifacts, deps_.store->ListArtifacts(job.id));
  for (const auto& a : artifacts) *response->add_artifacts() = ToProto(a);
  return grpc::Status::OK;
}

grpc::Status JobsService::FetchArtifact(grpc::ServerContext* context,
                                        const v1::FetchArtifactRequest* request,
                                        grpc::ServerWriter<v1::ArtifactChunk>* writer) {
  RGBD_GRPC_ASSIGN_OR_RETURN(Principal who, Caller(deps_, context));
  RGBD_GRPC_RETURN_IF_ERROR(RequireRole(who, {Role::kClient, Role::kAdmin}));
  RGBD_GRPC_ASSIGN_OR_RETURN(auto job, VisibleJob(deps_, who, request->job_id()));
  RGBD_GRPC_ASSIGN_OR_RETURN(auto artifact, deps_.store->GetArtifact(job.id, request->name()));
  if (!artifact) return NotFound("artifact", request->name());
  if (request->offset() < 0 || request->offset() > artifact->size) {
    return grpc::Status(grpc::StatusCode::OUT_OF_RANGE,
                        absl::StrCat("offset ", request->offset(), " outside [0, ",
                                     artifact->size, "]"));
  }
  constexpr int64_t kChunk = 1 << 20;
  int64_t offset = request->offset();
  do {
    if (context->IsCancelled()) return grpc::Status(grpc::StatusCode::CANCELLED, "canceled");
    int64_t n = std::min(kChunk, artifact->size - offset);
    RGBD_GRPC_ASSIGN_OR_RETURN(std::string data, deps_.blobs->Read(artifact->blob, offset, n));
    v1::ArtifactChunk chunk;
    chunk.set_offset(offset);
    chunk.set_total_size(artifact->size);
    chunk.set_xxh64(artifact->xxh64);
    *chunk.mutable_data() = std::move(data);
    if (!writer->Write(chunk)) return grpc::Status::OK;
    offset += n;
  } while (offset < artifact->size);
  return grpc::Status::OK;
}

grpc::Status JobsService::DeleteJob(grpc::ServerContext* context, const v1::DeleteJobRequest* request,
                                    v1::DeleteResponse* response) {
  RGBD_GRPC_ASSIGN_OR_RETURN(Principal who, Caller(deps_, context));
  RGBD_GRPC_ASSIGN_OR_RETURN(Deletion deleted, server::DeleteJob(deps_, who, request->job_id()));
  *response = DeleteProto(deleted);
  return grpc::Status::OK;
}

// ---------------------------------------------------------------------------------------------
// Worker

grpc::Status WorkerService::LeaseJob(grpc::ServerContext* context,
                                     const v1::LeaseJobRequest* request,
                                     v1::LeaseJobResponse* response) {
  RGBD_GRPC_ASSIGN_OR_RETURN(Principal who, Caller(deps_, context));
  RGBD_GRPC_RETURN_IF_ERROR(RequireRole(who, {Role::kWorker, Role::kAdmin}));
  std::string worker_id = request->worker_id().empty() ? who.name : request->worker_id();
  int64_t wait_ms = std::clamp<int64_t>(request->wait_ms(), 0, deps_.max_lease_wait_ms);
  // Never wait past the caller's deadline.
  auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
                  context->deadline() - std::chrono::system_clock::now())
                  .count();
  wait_ms = std::max<int64_t>(0, std::min<int64_t>(wait_ms, left - 100));
  if (Draining(deps_)) {
    response->set_leased(false);
    return grpc::Status::OK;
  }
  RGBD_GRPC_ASSIGN_OR_RETURN(auto grant, deps_.queue->Lease(worker_id, wait_ms));
  response->set_leased(grant.has_value());
  if (!grant) return grpc::Status::OK;
  auto session = deps_.store->GetSession(grant->job.session_id);
  if (!session.ok() || !session->has_value()) {
    (void)deps_.queue->Fail(grant->job.id, grant->lease_id, "the job's session is missing", false);
    return grpc::Status(grpc::StatusCode::INTERNAL, "leased a job without a session");
  }
  RGBD_GRPC_ASSIGN_OR_RETURN(auto counts, Counts(deps_, grant->job.session_id));
  deps_.ingestor->live().ForgetProgress(grant->job.id);  // a previous lease's live progress
  *response->mutable_job() = ToProto(grant->job);
  *response->mutable_session() = ToProto(**session, counts);
  response->set_lease_id(grant->lease_id);
  response->set_lease_ms(static_cast<int32_t>(grant->lease_ms));
  spdlog::info("job {} leased by {} (attempt {})", grant->job.id, worker_id, grant->job.attempts);
  return grpc::Status::OK;
}

grpc::Status WorkerService::Heartbeat(grpc::ServerContext* context,
                                      const v1::HeartbeatRequest* request,
                                      v1::HeartbeatResponse* response) {
  RGBD_GRPC_ASSIGN_OR_RETURN(Principal who, Caller(deps_, context));
  RGBD_GRPC_RETURN_IF_ERROR(RequireRole(who, {Role::kWorker, Role::kAdmin}));
  // Before the queue's heartbeat, which wakes the job's watchers: they then see this progress.
  if (request->has_live() && deps_.queue->CheckLease(request->job_id(), request->lease_id()).ok()) {
    deps_.ingestor->live().PutProgress(request->job_id(), request->live());
  }
  RGBD_GRPC_ASSIGN_OR_RETURN(auto result,
                             deps_.queue->Heartbeat(request->job_id(), request->lease_id(),
                                                    FromProto(*request)));
  response->set_cancel(result.cancel);
  response->set_lease_lost(result.lease_lost);
  response->set_lease_ms(static_cast<int32_t>(result.lease_ms));
  return grpc::Status::OK;
}

grpc::Status WorkerService::FetchFrames(grpc::ServerContext* context,
                                        const v1::FetchFramesRequest* request,
                                        grpc::ServerWriter<v1::Frame>* writer) {
  RGBD_GRPC_ASSIGN_OR_RETURN(Principal who, Caller(deps_, context));
  RGBD_GRPC_RETURN_IF_ERROR(RequireRole(who, {Role::kWorker, Role::kAdmin}));
  RGBD_GRPC_RETURN_IF_ERROR(deps_.queue->CheckLease(request->job_id(), request->lease_id()));
  RGBD_GRPC_ASSIGN_OR_RETURN(auto job, deps_.queue->Get(request->job_id()));
  if (!job) return NotFound("job", request->job_id());
  RGBD_GRPC_ASSIGN_OR_RETURN(auto session, deps_.store->GetSession(job->session_id));
  if (!session) return NotFound("session", job->session_id);
  int32_t begin = std::max(0, request->begin());
  int32_t end = request->end() <= 0 ? session->expected_frames
                                    : std::min(request->end(), session->expected_frames);
  std::set<int32_t> sent;
  constexpr int32_t kBatch = 32;
  while (true) {
    // Read before the scan: a frame stored during the scan changes it, so the wait below returns.
    const uint64_t seen = deps_.ingestor->live().version();
    int32_t cursor = begin;
    bool sent_any = false;
    while (cursor < end) {
      RGBD_GRPC_ASSIGN_OR_RETURN(auto frames,
                                 deps_.store->ListFrames(session->id, cursor, end));
      if (frames.empty()) break;
      int32_t n = 0;
      for (const auto& f : frames) {
        cursor = f.index + 1;
        if (sent.count(f.index)) continue;
        if (context->IsCancelled()) return grpc::Status(grpc::StatusCode::CANCELLED, "canceled");
        RGBD_GRPC_ASSIGN_OR_RETURN(auto payloads, ReadFramePayloads(*deps_.blobs, f));
        v1::Frame out;
        out.set_session_id(session->id);
        out.set_index(f.index);
        out.set_color_timestamp(f.color_timestamp);
        out.set_depth_timestamp(f.depth_timestamp);
        *out.mutable_color() = std::move(payloads.color);
        *out.mutable_depth() = std::move(payloads.depth);
        out.set_color_xxh64(f.color_xxh64);
        out.set_depth_xxh64(f.depth_xxh64);
        if (!writer->Write(out)) return grpc::Status::OK;
        sent.insert(f.index);
        sent_any = true;
        if (++n >= kBatch) break;
      }
    }
    if (!request->follow()) return grpc::Status::OK;
    // The next scan starts after the frames sent without a gap (a late frame may fill a gap).
    while (begin < end && sent.count(begin)) ++begin;
    // Live: keep going until the session is committed and everything stored was sent.
    RGBD_GRPC_ASSIGN_OR_RETURN(session, deps_.store->GetSession(session->id));
    if (!session) return NotFound("session", job->session_id);  // deleted meanwhile
    if (session->committed && !sent_any) {
      RGBD_GRPC_ASSIGN_OR_RETURN(auto counts, Counts(deps_, session->id));
      if (counts.frames <= static_cast<int32_t>(sent.size())) return grpc::Status::OK;
    }
    if (context->IsCancelled()) return grpc::Status(grpc::StatusCode::CANCELLED, "canceled");
    if (Draining(deps_)) return grpc::Status(grpc::StatusCode::UNAVAILABLE, "server is draining");
    RGBD_GRPC_RETURN_IF_ERROR(deps_.queue->CheckLease(request->job_id(), request->lease_id()));
    // Nothing new: sleep until a live frame is stored or a session committed (live_jobs.h); the
    // timeout bounds how late a cancel, a lost lease or a drain is noticed.
    if (!sent_any) deps_.ingestor->live().WaitForChange(seen, std::chrono::milliseconds(500));
  }
}

grpc::Status WorkerService::UploadArtifact(grpc::ServerContext* context,
                                           grpc::ServerReader<v1::UploadArtifactRequest>* reader,
                                           v1::UploadArtifactResponse* response) {
  RGBD_GRPC_ASSIGN_OR_RETURN(Principal who, Caller(deps_, context));
  RGBD_GRPC_RETURN_IF_ERROR(RequireRole(who, {Role::kWorker, Role::kAdmin}));
  v1::UploadArtifactRequest message;
  if (!reader->Read(&message)) {
    return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, "empty upload");
  }
  const std::string job_id = message.job_id();
  const std::string lease_id = message.lease_id();
  const std::string name = message.name();
  if (!ValidArtifactName(name)) {
    return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                        absl::StrCat("bad artifact name '", name, "'"));
  }
  RGBD_GRPC_RETURN_IF_ERROR(deps_.queue->CheckLease(job_id, lease_id));
  std::string key = absl::StrCat("artifacts/", job_id, "/", NewId(name));
  RGBD_GRPC_ASSIGN_OR_RETURN(auto writer, deps_.blobs->NewWriter(key));
  std::unique_ptr<XXH64_state_t, decltype(&XXH64_freeState)> hash(XXH64_createState(),
                                                                   &XXH64_freeState);
  XXH64_reset(hash.get(), 0);
  uint64_t declared = 0;
  bool has_declared = false;
  do {
    if (!message.data().empty()) {
      if (writer->size() + static_cast<int64_t>(message.data().size()) > deps_.max_artifact_bytes) {
        return grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                            absl::StrCat("artifact exceeds max_artifact_bytes ",
                                         deps_.max_artifact_bytes));
      }
      XXH64_update(hash.get(), message.data().data(), message.data().size());
      RGBD_GRPC_RETURN_IF_ERROR(writer->Append(message.data()));
    }
    if (message.xxh64() != 0) {
      declared = message.xxh64();
      has_declared = true;
    }
  } while (reader->Read(&message));
  if (context->IsCancelled()) return grpc::Status(grpc::StatusCode::CANCELLED, "canceled");
  uint64_t actual = XXH64_digest(hash.get());
  if (!has_declared && !(writer->size() == 0)) {
    return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                        "the last message of an upload must carry the artifact's xxh64");
  }
  if (has_declared && declared != actual) {
    return grpc::Status(grpc::StatusCode::DATA_LOSS,
                        absl::StrCat("artifact ", name, " xxh64 mismatch: declared ",
                                     absl::Hex(declared), ", received ", absl::Hex(actual)));
  }
  RGBD_GRPC_RETURN_IF_ERROR(deps_.queue->CheckLease(job_id, lease_id));
  RGBD_GRPC_RETURN_IF_ERROR(writer->Commit());
  ArtifactRecord record;
  record.job_id = job_id;
  record.name = name;
  record.size = writer->size();
  record.xxh64 = actual;
  record.content_type = ContentTypeFor(name);
  record.blob = key;
  auto old = deps_.store->PutArtifact(record);
  if (!old.ok()) {
    (void)deps_.blobs->Delete(key);
    return ToGrpc(old.status());
  }
  if (old->has_value()) (void)deps_.blobs->Delete(**old);
  *response->mutable_artifact() = ToProto(record);
  return grpc::Status::OK;
}

grpc::Status WorkerService::CompleteJob(grpc::ServerContext* context,
                                        const v1::CompleteJobRequest* request, v1::Job* response) {
  RGBD_GRPC_ASSIGN_OR_RETURN(Principal who, Caller(deps_, context));
  RGBD_GRPC_RETURN_IF_ERROR(RequireRole(who, {Role::kWorker, Role::kAdmin}));
  RGBD_GRPC_ASSIGN_OR_RETURN(auto job, deps_.queue->Complete(request->job_id(), request->lease_id(),
                                                             request->report_json()));
  spdlog::info("job {} succeeded", job.id);
  *response = ToProto(job);
  return grpc::Status::OK;
}

grpc::Status WorkerService::FailJob(grpc::ServerContext* context, const v1::FailJobRequest* request,
                                    v1::Job* response) {
  RGBD_GRPC_ASSIGN_OR_RETURN(Principal who, Caller(deps_, context));
  RGBD_GRPC_RETURN_IF_ERROR(RequireRole(who, {Role::kWorker, Role::kAdmin}));
  RGBD_GRPC_ASSIGN_OR_RETURN(auto job, deps_.queue->Fail(request->job_id(), request->lease_id(),
                                                         request->error(), request->retryable()));
  spdlog::info("job {} failed ({}): {} -> {}", job.id, request->retryable() ? "retryable" : "final",
               request->error(), JobStateName(job.state));
  *response = ToProto(job);
  return grpc::Status::OK;
}

}  // namespace rgbd::server

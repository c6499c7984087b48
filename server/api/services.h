// The gRPC services of rgbd.v1 (Capture, Jobs, Worker): authentication, role checks and the
// conversion between proto and domain types. The logic lives in FrameIngestor, MetadataStore and
// JobQueue (tested without a network).
#pragma once

#include <atomic>
#include <memory>

#include "proto/rgbd/v1/rgbd.grpc.pb.h"
#include "server/api/ingest.h"
#include "server/auth/auth.h"
#include "server/queue/job_queue.h"
#include "server/store/blob_store.h"
#include "server/store/metadata_store.h"

namespace rgbd::server {

// What the services share. Not owned.
struct ServiceDeps {
  MetadataStore* store = nullptr;
  BlobStore* blobs = nullptr;
  JobQueue* queue = nullptr;
  Authenticator* auth = nullptr;
  FrameIngestor* ingestor = nullptr;
  const std::atomic<bool>* draining = nullptr;  // true once SIGTERM arrived
  int64_t max_artifact_bytes = int64_t{4} << 30;
  int32_t max_lease_wait_ms = 30'000;
};

// Resolves the caller of a gRPC call from its `authorization` metadata.
absl::StatusOr<Principal> Caller(const ServiceDeps& deps, grpc::ServerContext* context);

// The per-token stream slots and the idle-stream watchdog of StreamFrames (issue 11 limits).
class StreamGuard;

class CaptureService final : public v1::Capture::Service {
 public:
  explicit CaptureService(ServiceDeps deps);
  ~CaptureService() override;
  grpc::Status CreateSession(grpc::ServerContext*, const v1::CreateSessionRequest*,
                             v1::Session*) override;
  grpc::Status StreamFrames(grpc::ServerContext*,
                            grpc::ServerReaderWriter<v1::FrameAck, v1::Frame>*) override;
  grpc::Status GetSession(grpc::ServerContext*, const v1::GetSessionRequest*,
                          v1::SessionStatus*) override;
  grpc::Status CommitSession(grpc::ServerContext*, const v1::CommitSessionRequest*,
                             v1::CommitSessionResponse*) override;
  grpc::Status ListSessions(grpc::ServerContext*, const v1::ListSessionsRequest*,
                            v1::ListSessionsResponse*) override;
  grpc::Status DeleteSession(grpc::ServerContext*, const v1::DeleteSessionRequest*, v1::DeleteResponse*) override;

 private:
  ServiceDeps deps_;
  std::unique_ptr<StreamGuard> guard_;
};

class JobsService final : public v1::Jobs::Service {
 public:
  explicit JobsService(ServiceDeps deps) : deps_(deps) {}
  grpc::Status GetJob(grpc::ServerContext*, const v1::GetJobRequest*, v1::Job*) override;
  grpc::Status ListJobs(grpc::ServerContext*, const v1::ListJobsRequest*,
                        v1::ListJobsResponse*) override;
  grpc::Status CancelJob(grpc::ServerContext*, const v1::CancelJobRequest*, v1::Job*) override;
  grpc::Status WatchJob(grpc::ServerContext*, const v1::WatchJobRequest*,
                        grpc::ServerWriter<v1::Job>*) override;
  grpc::Status ListArtifacts(grpc::ServerContext*, const v1::ListArtifactsRequest*,
                             v1::ListArtifactsResponse*) override;
  grpc::Status FetchArtifact(grpc::ServerContext*, const v1::FetchArtifactRequest*,
                             grpc::ServerWriter<v1::ArtifactChunk>*) override;
  grpc::Status DeleteJob(grpc::ServerContext*, const v1::DeleteJobRequest*, v1::DeleteResponse*) override;

 private:
  ServiceDeps deps_;
};

class WorkerService final : public v1::Worker::Service {
 public:
  explicit WorkerService(ServiceDeps deps) : deps_(deps) {}
  grpc::Status LeaseJob(grpc::ServerContext*, const v1::LeaseJobRequest*,
                        v1::LeaseJobResponse*) override;
  grpc::Status Heartbeat(grpc::ServerContext*, const v1::HeartbeatRequest*,
                         v1::HeartbeatResponse*) override;
  grpc::Status FetchFrames(grpc::ServerContext*, const v1::FetchFramesRequest*,
                           grpc::ServerWriter<v1::Frame>*) override;
  grpc::Status UploadArtifact(grpc::ServerContext*, grpc::ServerReader<v1::UploadArtifactRequest>*,
                              v1::UploadArtifactResponse*) override;
  grpc::Status CompleteJob(grpc::ServerContext*, const v1::CompleteJobRequest*, v1::Job*) override;
  grpc::Status FailJob(grpc::ServerContext*, const v1::FailJobRequest*, v1::Job*) override;

 private:
  ServiceDeps deps_;
};

// Content type served for an artifact name (by extension).
std::string ContentTypeFor(const std::string& name);
// Artifact names: 1-128 of [A-Za-z0-9._-], not starting with '.'.
bool ValidArtifactName(const std::string& name);

}  // namespace rgbd::server

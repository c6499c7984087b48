// An in-process fake of the server's Capture and Jobs services for the SDK's unit tests: frames
// and artifacts in memory, with switches that drop streams to exercise resume and retry.
#pragma once

#include <atomic>
#include <map>
#include <memory>
#include <mutex>
#include <string>

#include <grpcpp/grpcpp.h>

#include "rgbd/v1/rgbd.grpc.pb.h"

namespace rgbd::client::testing {

class FakeServer final : public v1::Capture::Service, public v1::Jobs::Service {
 public:
  FakeServer();
  ~FakeServer() override;
  const std::string& address() const { return address_; }

  // Switches.
  std::atomic<int> drop_stream_after{-1};   // end a frame stream with UNAVAILABLE after this many frames (once)
  std::atomic<int> drop_fetch_after_chunks{-1};  // end an artifact stream after this many chunks (once)
  std::atomic<int> chunk_size{1000};
  std::atomic<int> get_job_delay_ms{0};     // GetJob answers this late (or when the call is cancelled)
  std::string required_token = "secret";

  // Observations.
  std::atomic<int> frames_received{0};
  std::atomic<int> streams_opened{0};
  std::mutex mutex;
  std::map<std::string, v1::Session> sessions;            // by id
  std::map<std::string, std::map<int, v1::Frame>> frames;  // session id -> index -> frame
  std::map<std::string, v1::Job> jobs;                     // by id
  std::map<std::string, std::map<std::string, std::string>> artifacts;  // job id -> name -> bytes

  // Capture.
  grpc::Status CreateSession(grpc::ServerContext* context, const v1::CreateSessionRequest* request,
                             v1::Session* response) override;
  grpc::Status StreamFrames(grpc::ServerContext* context,
                            grpc::ServerReaderWriter<v1::FrameAck, v1::Frame>* stream) override;
  grpc::Status GetSession(grpc::ServerContext* context, const v1::GetSessionRequest* request,
                          v1::SessionStatus* response) override;
  grpc::Status CommitSession(grpc::ServerContext* context, const v1::CommitSessionRequest* request,
                             v1::CommitSessionResponse* response) override;
  // Jobs.
  grpc::Status GetJob(grpc::ServerContext* context, const v1::GetJobRequest* request, v1::Job* response) override;
  grpc::Status ListJobs(grpc::ServerContext* context, const v1::ListJobsRequest* request,
                        v1::ListJobsResponse* response) override;
  grpc::Status CancelJob(grpc::ServerContext* context, const v1::CancelJobRequest* request,
                         v1::Job* response) override;
  grpc::Status WatchJob(grpc::ServerContext* context, const v1::WatchJobRequest* request,
                        grpc::ServerWriter<v1::Job>* writer) override;
  grpc::Status ListArtifacts(grpc::ServerContext* context, const v1::ListArtifactsRequest* request,
                             v1::ListArtifactsResponse* response) override;
  grpc::Status FetchArtifact(grpc::ServerContext* context, const v1::FetchArtifactRequest* request,
                             grpc::ServerWriter<v1::ArtifactChunk>* writer) override;

 private:
  grpc::Status CheckToken(grpc::ServerContext* context) const;
  std::unique_ptr<grpc::Server> server_;
  std::string address_;
  int next_id_ = 1;
};

}  // namespace rgbd::client::testing

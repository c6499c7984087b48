#include "client/sdk/fake_server.h"

#include <thread>

#include <fmt/format.h>

#include "common/codec/frame_codec.h"

namespace rgbd::client::testing {

FakeServer::FakeServer() {
  grpc::ServerBuilder builder;
  int port = 0;
  builder.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(), &port);
  builder.RegisterService(static_cast<v1::Capture::Service*>(this));
  builder.RegisterService(static_cast<v1::Jobs::Service*>(this));
  builder.SetMaxReceiveMessageSize(64 << 20);
  server_ = builder.BuildAndStart();
  address_ = fmt::format("127.0.0.1:{}", port);
}

FakeServer::~FakeServer() { server_->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(1)); }

grpc::Status FakeServer::CheckToken(grpc::ServerContext* context) const {
  auto it = context->client_metadata().find("authorization");
  if (it == context->client_metadata().end() ||
      std::string(it->second.data(), it->second.size()) != "Bearer " + required_token) {
    return grpc::Status(grpc::StatusCode::UNAUTHENTICATED, "bad token");
  }
  return grpc::Status::OK;
}

grpc::Status FakeServer::CreateSession(grpc::ServerContext* context, const v1::CreateSessionRequest* request,
                                       v1::Session* response) {
  if (grpc::Status s = CheckToken(context); !s.ok()) return s;
  std::lock_guard<std::mutex> lock(mutex);
  for (const auto& [id, session] : sessions) {
    if (!request->client_key().empty() && session.device() == request->device() + "|" + request->client_key()) {
      *response = session;
      return grpc::Status::OK;
    }
  }
  v1::Session session;
  session.set_session_id(fmt::format("s{}", next_id_++));
  session.set_name(request->name());
  session.set_device(request->device() + "|" + request->client_key());  // the fake keeps the key here
  *session.mutable_calibration() = request->calibration();
  session.set_expected_frames(request->expected_frames());
  session.set_color_codec(request->color_codec());
  session.set_depth_codec(request->depth_codec());
  session.set_pipeline_options_json(request->pipeline_options_json());
  session.set_live(request->live());
  sessions[session.session_id()] = session;
  *response = session;
  return grpc::Status::OK;
}

grpc::Status FakeServer::StreamFrames(grpc::ServerContext* context,
                                      grpc::ServerReaderWriter<v1::FrameAck, v1::Frame>* stream) {
  if (grpc::Status s = CheckToken(context); !s.ok()) return s;
  ++streams_opened;
  v1::Frame frame;
  std::string session_id;
  int in_stream = 0;
  while (stream->Read(&frame)) {
    if (!frame.session_id().empty()) session_id = frame.session_id();
    ++frames_received;
    ++in_stream;
    const int drop = drop_stream_after.load();
    if (drop >= 0 && in_stream > drop) {
      drop_stream_after = -1;
      return grpc::Status(grpc::StatusCode::UNAVAILABLE, "fake drop");
    }
    v1::FrameAck ack;
    ack.set_index(frame.index());
    {
      std::lock_guard<std::mutex> lock(mutex);
      auto it = sessions.find(session_id);
      if (it == sessions.end()) return grpc::Status(grpc::StatusCode::NOT_FOUND, "unknown session");
      if (it->second.committed()) return grpc::Status(grpc::StatusCode::FAILED_PRECONDITION, "committed");
      if (codec::Xxh64(frame.color()) != frame.color_xxh64() || codec::Xxh64(frame.depth()) != frame.depth_xxh64()) {
        ack.set_result(v1::FrameAck::RESULT_REJECTED);
        ack.set_code(static_cast<int>(grpc::StatusCode::DATA_LOSS));
        ack.set_message("checksum mismatch");
      } else if (frames[session_id].count(frame.index())) {
        ack.set_result(v1::FrameAck::RESULT_DUPLICATE);
      } else {
        frames[session_id][frame.index()] = frame;
        it->second.set_stored_frames(static_cast<int>(frames[session_id].size()));
        ack.set_result(v1::FrameAck::RESULT_STORED);
      }
    }
    // Acknowledge with a small delay, so a client that ignores its window would show it.
    std::this_thread::sleep_for(std::chrono::microseconds(200));
    if (!stream->Write(ack)) break;
  }
  return grpc::Status::OK;
}

grpc::Status FakeServer::GetSession(grpc::ServerContext* context, const v1::GetSessionRequest* request,
                                    v1::SessionStatus* response) {
  if (grpc::Status s = CheckToken(context); !s.ok()) return s;
  std::lock_guard<std::mutex> lock(mutex);
  auto it = sessions.find(request->session_id());
  if (it == sessions.end()) return grpc::Status(grpc::StatusCode::NOT_FOUND, "unknown session");
  *response->mutable_session() = it->second;
  int begin = -1, last = -2;
  for (const auto& [index, frame] : frames[request->session_id()]) {
    if (index != last + 1) {
      if (begin >= 0) {
        v1::IndexRange* range = response->add_stored();
        range->set_begin(begin);
        range->set_end(last + 1);
      }
      begin = index;
    }
    last = index;
  }
  if (begin >= 0) {
    v1::IndexRange* range = response->add_stored();
    range->set_begin(begin);
    range->set_end(last + 1);
  }
  return grpc::Status::OK;
}

grpc::Status FakeServer::CommitSession(grpc::ServerContext* context, const v1::CommitSessionRequest* request,
                                       v1::CommitSessionResponse* response) {
  if (grpc::Status s = CheckToken(context); !s.ok()) return s;
  std::lock_guard<std::mutex> lock(mutex);
  auto it = sessions.find(request->session_id());
  if (it == sessions.end()) return grpc::Status(grpc::StatusCode::NOT_FOUND, "unknown session");
  if (frames[request->session_id()].empty()) return grpc::Status(grpc::StatusCode::FAILED_PRECONDITION, "empty");
  if (!it->second.committed()) {
    it->second.set_committed(true);
    it->second.set_job_id(fmt::format("j{}", next_id_++));
    v1::Job job;
    job.set_job_id(it->second.job_id());
    job.set_session_id(it->first);
    job.set_state(v1::JOB_STATE_QUEUED);
    jobs[job.job_id()] = job;
  }
  response->set_job_id(it->second.job_id());
  return grpc::Status::OK;
}

grpc::Status FakeServer::GetJob(grpc::ServerContext* context, const v1::GetJobRequest* request, v1::Job* response) {
  if (grpc::Status s = CheckToken(context); !s.ok()) return s;
  for (int waited = 0; waited < get_job_delay_ms && !context->IsCancelled(); waited += 10) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  std::lock_guard<std::mutex> lock(mutex);
  auto it = jobs.find(request->job_id());
  if (it == jobs.end()) return grpc::Status(grpc::StatusCode::NOT_FOUND, "unknown job");
  *response = it->second;
  return grpc::Status::OK;
}

grpc::Status FakeServer::ListJobs(grpc::ServerContext* context, const v1::ListJobsRequest* request,
                                  v1::ListJobsResponse* response) {
  if (grpc::Status s = CheckToken(context); !s.ok()) return s;
  std::lock_guard<std::mutex> lock(mutex);
  for (const auto& [id, job] : jobs) {
    if (request->state() == v1::JOB_STATE_UNSPECIFIED || request->state() == job.state()) *response->add_jobs() = job;
  }
  return grpc::Status::OK;
}

grpc::Status FakeServer::CancelJob(grpc::ServerContext* context, const v1::CancelJobRequest* request,
                                   v1::Job* response) {
  if (grpc::Status s = CheckToken(context); !s.ok()) return s;
  std::lock_guard<std::mutex> lock(mutex);
  auto it = jobs.find(request->job_id());
  if (it == jobs.end()) return grpc::Status(grpc::StatusCode::NOT_FOUND, "unknown job");
  it->second.set_state(v1::JOB_STATE_CANCELED);
  *response = it->second;
  return grpc::Status::OK;
}

grpc::Status FakeServer::WatchJob(grpc::ServerContext* context, const v1::WatchJobRequest* request,
                                  grpc::ServerWriter<v1::Job>* writer) {
  if (grpc::Status s = CheckToken(context); !s.ok()) return s;
  std::string last;
  for (;;) {
    v1::Job job;
    {
      std::lock_guard<std::mutex> lock(mutex);
      auto it = jobs.find(request->job_id());
      if (it == jobs.end()) return grpc::Status(grpc::StatusCode::NOT_FOUND, "unknown job");
      job = it->second;
    }
    const std::string now = job.SerializeAsString();
    if (now != last) {
      if (!writer->Write(job)) return grpc::Status::OK;
      last = now;
    }
    if (job.state() == v1::JOB_STATE_SUCCEEDED || job.state() == v1::JOB_STATE_FAILED ||
        job.state() == v1::JOB_STATE_CANCELED || context->IsCancelled()) {
      return grpc::Status::OK;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
}

grpc::Status FakeServer::ListArtifacts(grpc::ServerContext* context, const v1::ListArtifactsRequest* request,
                                       v1::ListArtifactsResponse* response) {
  if (grpc::Status s = CheckToken(context); !s.ok()) return s;
  std::lock_guard<std::mutex> lock(mutex);
  for (const auto& [name, bytes] : artifacts[request->job_id()]) {
    v1::Artifact* artifact = response->add_artifacts();
    artifact->set_name(name);
    artifact->set_size(static_cast<int64_t>(bytes.size()));
    artifact->set_xxh64(codec::Xxh64(bytes));
  }
  return grpc::Status::OK;
}

grpc::Status FakeServer::FetchArtifact(grpc::ServerContext* context, const v1::FetchArtifactRequest* request,
                                       grpc::ServerWriter<v1::ArtifactChunk>* writer) {
  if (grpc::Status s = CheckToken(context); !s.ok()) return s;
  std::string bytes;
  {
    std::lock_guard<std::mutex> lock(mutex);
    auto it = artifacts[request->job_id()].find(request->name());
    if (it == artifacts[request->job_id()].end()) return grpc::Status(grpc::StatusCode::NOT_FOUND, "no artifact");
    bytes = it->second;
  }
  if (request->offset() < 0 || request->offset() > static_cast<int64_t>(bytes.size())) {
    return grpc::Status(grpc::StatusCode::OUT_OF_RANGE, "offset");
  }
  int chunks = 0;
  for (size_t offset = request->offset(); offset < bytes.size(); offset += chunk_size) {
    const int drop = drop_fetch_after_chunks.load();
    if (drop >= 0 && chunks >= drop) {
      drop_fetch_after_chunks = -1;
      return grpc::Status(grpc::StatusCode::UNAVAILABLE, "fake drop");
    }
    v1::ArtifactChunk chunk;
    chunk.set_offset(static_cast<int64_t>(offset));
    chunk.set_data(bytes.substr(offset, chunk_size));
    chunk.set_total_size(static_cast<int64_t>(bytes.size()));
    chunk.set_xxh64(codec::Xxh64(bytes));
    if (!writer->Write(chunk)) return grpc::Status::OK;
    ++chunks;
  }
  return grpc::Status::OK;
}

}  // namespace rgbd::client::testing

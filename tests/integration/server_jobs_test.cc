// Jobs over gRPC and HTTP on loopback: a test worker leases, heartbeats, uploads artifacts and
// completes; WatchJob and the HTTP gateway see it; cancel and lease expiry.
// server_test_util.h (Eigen, via the dataset headers) must come before httplib.h, whose system
// headers define macros that break Eigen's templates.
#include "tests/integration/server_test_util.h"

#include <httplib.h>

#include <nlohmann/json.hpp>

namespace rgbd::server::testing {
namespace {

class JobsTest : public ServerFixture {
 protected:
  // A committed one-frame session; returns its job id.
  std::string CommittedJob(const std::string& token) {
    const auto& tum = TumFrames(1);
    std::string session = CreateSession(1, token);
    auto r = Stream(*capture_, token, {ToFrame(session, 0, tum[0])});
    EXPECT_TRUE(r.status.ok());
    v1::CommitSessionRequest commit;
    commit.set_session_id(session);
    v1::CommitSessionResponse committed;
    EXPECT_TRUE(capture_->CommitSession(Ctx(token).get(), commit, &committed).ok());
    return committed.job_id();
  }
  v1::LeaseJobResponse Lease(const std::string& worker_id, int wait_ms = 2000) {
    v1::LeaseJobRequest req;
    req.set_worker_id(worker_id);
    req.set_wait_ms(wait_ms);
    v1::LeaseJobResponse lease;
    EXPECT_TRUE(worker_->LeaseJob(Ctx(worker_token_).get(), req, &lease).ok());
    return lease;
  }
  grpc::Status Upload(const v1::LeaseJobResponse& lease, const std::string& name,
                      const std::string& content, uint64_t declared_xxh64,
                      v1::UploadArtifactResponse* response) {
    auto ctx = Ctx(worker_token_);
    auto writer = worker_->UploadArtifact(ctx.get(), response);
    const size_t kChunk = 100'000;
    for (size_t offset = 0; offset < content.size() || offset == 0; offset += kChunk) {
      v1::UploadArtifactRequest m;
      if (offset == 0) {
        m.set_job_id(lease.job().job_id());
        m.set_lease_id(lease.lease_id());
        m.set_name(name);
      }
      m.set_data(content.substr(offset, kChunk));
      if (offset + kChunk >= content.size()) m.set_xxh64(declared_xxh64);
      if (!writer->Write(m)) break;
      if (content.empty()) break;
    }
    writer->WritesDone();
    return writer->Finish();
  }
  httplib::Client Http() {
    httplib::Client c("127.0.0.1", app_->http_port());
    c.set_read_timeout(10, 0);
    return c;
  }
};

TEST_F(JobsTest, WorkerLifecycleWatchFetchAndHttp) {
  StartServer();
  std::string job_id = CommittedJob(client_token_);

  // Watch from the start in a thread: it must see running with progress, then succeeded.
  std::vector<v1::Job> seen;
  std::thread watcher([&] {
    v1::WatchJobRequest req;
    req.set_job_id(job_id);
    auto ctx = Ctx(client_token_, 60);
    auto reader = jobs_->WatchJob(ctx.get(), req);
    v1::Job job;
    while (reader->Read(&job)) seen.push_back(job);
    EXPECT_TRUE(reader->Finish().ok());
  });

  auto lease = Lease("w1");
  ASSERT_TRUE(lease.leased());
  EXPECT_EQ(lease.job().job_id(), job_id);
  EXPECT_EQ(lease.job().state(), v1::JOB_STATE_RUNNING);
  EXPECT_EQ(lease.lease_ms(), 30'000);
  EXPECT_EQ(lease.session().stored_frames(), 1);
  // No second lease of the same job.
  EXPECT_FALSE(Lease("w2", 100).leased());

  for (double p : {0.25, 0.5, 0.75}) {
    v1::HeartbeatRequest hb;
    hb.set_job_id(job_id);
    hb.set_lease_id(lease.lease_id());
    hb.set_stage("odometry");
    hb.set_stage_progress(p);
    hb.set_progress(p);
    v1::HeartbeatResponse hr;
    ASSERT_TRUE(worker_->Heartbeat(Ctx(worker_token_).get(), hb, &hr).ok());
    EXPECT_FALSE(hr.cancel());
    EXPECT_FALSE(hr.lease_lost());
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }

  std::string mesh(350'000, '\0');
  for (size_t i = 0; i < mesh.size(); ++i) mesh[i] = static_cast<char>((i * 7919) >> 3);
  v1::UploadArtifactResponse uploaded;
  // A wrong checksum is refused and nothing is listed.
  EXPECT_EQ(Upload(lease, "mesh.ply", mesh, codec::Xxh64(mesh) + 1, &uploaded).error_code(),
            grpc::StatusCode::DATA_LOSS);
  EXPECT_EQ(Upload(lease, "../evil", mesh, codec::Xxh64(mesh), &uploaded).error_code(),
            grpc::StatusCode::INVALID_ARGUMENT);
  ASSERT_TRUE(Upload(lease, "mesh.ply", mesh, codec::Xxh64(mesh), &uploaded).ok());
  EXPECT_EQ(uploaded.artifact().size(), static_cast<int64_t>(mesh.size()));
  const std::string report = R"({"frames": 1})";
  ASSERT_TRUE(Upload(lease, "report.json", report, codec::Xxh64(report), &uploaded).ok());
  EXPECT_EQ(CountFiles("artifacts"), 2);

  v1::CompleteJobRequest complete;
  complete.set_job_id(job_id);
  complete.set_lease_id(lease.lease_id());
  complete.set_report_json(report);
  v1::Job done;
  ASSERT_TRUE(worker_->CompleteJob(Ctx(worker_token_).get(), complete, &done).ok());
  EXPECT_EQ(done.state(), v1::JOB_STATE_SUCCEEDED);
  watcher.join();
  ASSERT_GE(seen.size(), 3u);
  EXPECT_EQ(seen.back().state(), v1::JOB_STATE_SUCCEEDED);
  for (size_t i = 1; i < seen.size(); ++i) EXPECT_GE(seen[i].progress(), seen[i - 1].progress());
  bool saw_running = false;
  for (const auto& j : seen) saw_running |= j.state() == v1::JOB_STATE_RUNNING && j.progress() > 0;
  EXPECT_TRUE(saw_running);

  // gRPC: list and fetch with an offset resume.
  v1::ListArtifactsRequest list_req;
  list_req.set_job_id(job_id);
  v1::ListArtifactsResponse list;
  ASSERT_TRUE(jobs_->ListArtifacts(Ctx(client_token_).get(), list_req, &list).ok());
  ASSERT_EQ(list.artifacts_size(), 2);
  EXPECT_EQ(list.artifacts(0).name(), "mesh.ply");
  EXPECT_EQ(list.artifacts(0).xxh64(), codec::Xxh64(mesh));
  EXPECT_EQ(list.artifacts(1).content_type(), "application/json");
  for (int64_t offset : {int64_t{0}, int64_t{123'456}}) {
    v1::FetchArtifactRequest fetch;
    fetch.set_job_id(job_id);
    fetch.set_name("mesh.ply");
    fetch.set_offset(offset);
    auto ctx = Ctx(client_token_);
    auto reader = jobs_->FetchArtifact(ctx.get(), fetch);
    std::string got;
    v1::ArtifactChunk chunk;
    while (reader->Read(&chunk)) {
      EXPECT_EQ(chunk.offset(), offset + static_cast<int64_t>(got.size()));
      EXPECT_EQ(chunk.total_size(), static_cast<int64_t>(mesh.size()));
      got += chunk.data();
    }
    ASSERT_TRUE(reader->Finish().ok());
    EXPECT_EQ(got, mesh.substr(offset));
  }
  v1::GetJobRequest get;
  get.set_job_id(job_id);
  v1::Job job;
  ASSERT_TRUE(jobs_->GetJob(Ctx(client_token_).get(), get, &job).ok());
  EXPECT_EQ(job.report_json(), report);
  EXPECT_DOUBLE_EQ(job.progress(), 1.0);

  // HTTP gateway.
  auto http = Http();
  httplib::Headers auth = {{"Authorization", "Bearer " + client_token_}};
  auto health = http.Get("/healthz");
  ASSERT_TRUE(health);
  EXPECT_EQ(health->status, 200);
  auto no_token = http.Get(("/v1/jobs/" + job_id).c_str());
  EXPECT_EQ(no_token->status, 401);
  auto other = http.Get(("/v1/jobs/" + job_id).c_str(),
                        httplib::Headers{{"Authorization", "Bearer " + other_token_}});
  EXPECT_EQ(other->status, 404);
  auto status = http.Get(("/v1/jobs/" + job_id).c_str(), auth);
  ASSERT_EQ(status->status, 200);
  auto json = nlohmann::json::parse(status->body);
  EXPECT_EQ(json["job"], job_id);
  EXPECT_EQ(json["state"], "succeeded");
  EXPECT_EQ(json["progress"], 1.0);
  EXPECT_TRUE(json.contains("stage") && json.contains("error"));
  auto all = http.Get("/v1/jobs", auth);
  EXPECT_EQ(nlohmann::json::parse(all->body)["jobs"].size(), 1u);

  std::string path = "/v1/jobs/" + job_id + "/artifacts/mesh.ply";
  auto whole = http.Get(path.c_str(), auth);
  ASSERT_EQ(whole->status, 200);
  EXPECT_EQ(whole->body, mesh);
  EXPECT_EQ(whole->get_header_value("Content-Type"), "application/x-ply");
  std::string etag = whole->get_header_value("ETag");
  EXPECT_FALSE(etag.empty());
  auto ranged_headers = auth;
  ranged_headers.emplace("Range", "bytes=1000-1999");
  auto part = http.Get(path.c_str(), ranged_headers);
  ASSERT_EQ(part->status, 206);
  EXPECT_EQ(part->body, mesh.substr(1000, 1000));
  auto cached_headers = auth;
  cached_headers.emplace("If-None-Match", etag);
  EXPECT_EQ(http.Get(path.c_str(), cached_headers)->status, 304);
  EXPECT_EQ(http.Get(("/v1/jobs/" + job_id + "/artifacts/none.ply").c_str(), auth)->status, 404);
}

TEST_F(JobsTest, CancelQueuedAndRunning) {
  StartServer();
  std::string queued = CommittedJob(client_token_);
  v1::CancelJobRequest cancel;
  cancel.set_job_id(queued);
  v1::Job job;
  ASSERT_TRUE(jobs_->CancelJob(Ctx(client_token_).get(), cancel, &job).ok());
  EXPECT_EQ(job.state(), v1::JOB_STATE_CANCELED);
  EXPECT_FALSE(Lease("w", 100).leased());  // removed from the queue

  std::string running = CommittedJob(client_token_);
  auto lease = Lease("w");
  ASSERT_TRUE(lease.leased());
  EXPECT_EQ(lease.job().job_id(), running);
  cancel.set_job_id(running);
  ASSERT_TRUE(jobs_->CancelJob(Ctx(client_token_).get(), cancel, &job).ok());
  EXPECT_EQ(job.state(), v1::JOB_STATE_CANCELED);
  v1::HeartbeatRequest hb;
  hb.set_job_id(running);
  hb.set_lease_id(lease.lease_id());
  v1::HeartbeatResponse hr;
  ASSERT_TRUE(worker_->Heartbeat(Ctx(worker_token_).get(), hb, &hr).ok());
  EXPECT_TRUE(hr.cancel());
  v1::CompleteJobRequest complete;
  complete.set_job_id(running);
  complete.set_lease_id(lease.lease_id());
  EXPECT_EQ(worker_->CompleteJob(Ctx(worker_token_).get(), complete, &job).error_code(),
            grpc::StatusCode::FAILED_PRECONDITION);
  // The worker takes the next job.
  std::string next = CommittedJob(client_token_);
  EXPECT_EQ(Lease("w").job().job_id(), next);
}

TEST_F(JobsTest, ExpiredLeaseIsLeasedAgainThenFails) {
  ServerOptions options;
  options.queue.lease_ms = 300;
  options.queue.max_attempts = 2;
  StartServer(options);
  std::string job_id = CommittedJob(client_token_);
  auto first = Lease("w1");
  ASSERT_TRUE(first.leased());
  // w1 goes silent; w2's long-poll gets the job once the lease has expired.
  auto start = std::chrono::steady_clock::now();
  auto second = Lease("w2", 5000);
  ASSERT_TRUE(second.leased());
  EXPECT_EQ(second.job().job_id(), job_id);
  EXPECT_EQ(second.job().attempts(), 2);
  EXPECT_GE(std::chrono::steady_clock::now() - start, std::chrono::milliseconds(150));
  v1::HeartbeatRequest hb;
  hb.set_job_id(job_id);
  hb.set_lease_id(first.lease_id());
  v1::HeartbeatResponse hr;
  ASSERT_TRUE(worker_->Heartbeat(Ctx(worker_token_).get(), hb, &hr).ok());
  EXPECT_TRUE(hr.lease_lost());
  // w2 goes silent too: after max_attempts the job fails with the reason.
  std::this_thread::sleep_for(std::chrono::milliseconds(400));
  EXPECT_FALSE(Lease("w3", 100).leased());
  v1::GetJobRequest get;
  get.set_job_id(job_id);
  v1::Job job;
  ASSERT_TRUE(jobs_->GetJob(Ctx(client_token_).get(), get, &job).ok());
  EXPECT_EQ(job.state(), v1::JOB_STATE_FAILED);
  EXPECT_NE(job.error().find("lease expired"), std::string::npos) << job.error();
}

}  // namespace
}  // namespace rgbd::server::testing

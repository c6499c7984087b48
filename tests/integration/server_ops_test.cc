// The server as operations see it (issues 11 and 12), in process on loopback:
//   - /metrics counts stored frames and bytes, open streams and failed calls by code;
//   - grpc.health.v1 (SERVING, per service too; NOT_SERVING once the drain starts), server
//     reflection lists the services, /readyz and /healthz;
//   - server-side deadlines: a unary call held up by a locked database and streams that run too
//     long end with DEADLINE_EXCEEDED, and the server keeps serving;
//   - a full or unwritable disk (fault hook in the blob store: ENOSPC, EACCES), a byte quota
//     (max_data_bytes) and a free-space floor (min_free_bytes): frames are refused with
//     RESOURCE_EXHAUSTED / UNAVAILABLE naming the disk, the frames acknowledged before come back
//     byte for byte, SQLite's integrity_check is "ok", and uploads work again once space returns.
#include <grpcpp/impl/codegen/client_unary_call.h>
#include <grpcpp/support/sync_stream.h>

#include <atomic>
#include <cerrno>
#include <set>
#include <sstream>
#include <thread>

#include "probes/grpc_probes.pb.h"  // generated from tests/integration/probes/
#include "server/store/sqlite_db.h"
#include "tests/integration/server_test_util.h"
// After the Eigen headers pulled in above (httplib.h brings macros that break them).
#include <httplib.h>

namespace rgbd::server::testing {
namespace {

namespace probes = rgbd::testing::probes;

class OpsTest : public ServerFixture {
 protected:
  std::shared_ptr<grpc::Channel> Channel() {
    return grpc::CreateChannel("127.0.0.1:" + std::to_string(app_->grpc_port()), grpc::InsecureChannelCredentials());
  }
  httplib::Result Get(const std::string& path) {
    httplib::Client http("127.0.0.1", app_->http_port());
    return http.Get(path);
  }
  // The value of one sample line of /metrics ("name" or "name{labels}"); -1 when missing.
  double Metric(const std::string& sample) {
    auto res = Get("/metrics");
    EXPECT_TRUE(res && res->status == 200);
    if (!res) return -1;
    std::istringstream lines(res->body);
    for (std::string line; std::getline(lines, line);) {
      if (line.rfind(sample + " ", 0) == 0) return std::stod(line.substr(sample.size() + 1));
    }
    return -1;
  }
  // grpc.health.v1.Health/Check, called by its path (the messages are ours, see the proto).
  grpc::Status HealthCheck(const std::string& service, probes::HealthCheckResponse* response) {
    grpc::internal::RpcMethod method("/grpc.health.v1.Health/Check", grpc::internal::RpcMethod::NORMAL_RPC);
    probes::HealthCheckRequest request;
    request.set_service(service);
    auto ctx = Ctx("", 10);
    auto channel = Channel();
    return grpc::internal::BlockingUnaryCall(channel.get(), method, ctx.get(), request, response);
  }
  std::vector<v1::Frame> Frames(const std::string& session, int begin, int end) {
    const auto& tum = TumFrames(end);
    std::vector<v1::Frame> frames;
    for (int i = begin; i < end; ++i) frames.push_back(ToFrame(session, i, tum[i]));
    return frames;
  }
  // Commits the session, leases its job as the worker and fetches every stored frame.
  std::vector<v1::Frame> CommitAndFetch(const std::string& session) {
    v1::CommitSessionRequest commit;
    commit.set_session_id(session);
    v1::CommitSessionResponse committed;
    EXPECT_TRUE(capture_->CommitSession(Ctx(client_token_).get(), commit, &committed).ok());
    v1::LeaseJobRequest lease_request;
    lease_request.set_wait_ms(2000);
    v1::LeaseJobResponse lease;
    EXPECT_TRUE(worker_->LeaseJob(Ctx(worker_token_).get(), lease_request, &lease).ok());
    EXPECT_EQ(lease.job().job_id(), committed.job_id());
    v1::FetchFramesRequest fetch;
    fetch.set_job_id(committed.job_id());
    fetch.set_lease_id(lease.lease_id());
    auto ctx = Ctx(worker_token_);
    auto reader = worker_->FetchFrames(ctx.get(), fetch);
    std::vector<v1::Frame> out;
    for (v1::Frame f; reader->Read(&f);) out.push_back(f);
    EXPECT_TRUE(reader->Finish().ok());
    return out;
  }
  // SQLite's own check of the database file, from a second connection.
  std::string IntegrityCheck() {
    auto db = SqliteDb::Open((dir_ / "rgbd.db").string());
    EXPECT_TRUE(db.ok()) << db.status();
    Statement stmt(**db, "PRAGMA integrity_check");
    auto row = stmt.Step();
    EXPECT_TRUE(row.ok() && *row);
    return stmt.Text(0);
  }
  // No temporary file of a refused write is left among the blobs.
  int CountTemporaries() {
    int n = 0;
    for (auto& e : std::filesystem::recursive_directory_iterator(dir_ / "blobs")) {
      if (e.path().extension() == ".tmp") ++n;
    }
    return n;
  }
};

void ExpectStored(const StreamResult& result, int count) {
  ASSERT_TRUE(result.status.ok()) << result.status.error_message();
  ASSERT_EQ(static_cast<int>(result.acks.size()), count);
  for (const auto& ack : result.acks) {
    EXPECT_EQ(ack.result(), v1::FrameAck::RESULT_STORED) << ack.index() << ": " << ack.message();
  }
}

// Every acknowledged frame comes back exactly as it was sent.
void ExpectSameFrames(const std::vector<v1::Frame>& fetched, const std::vector<v1::Frame>& sent) {
  ASSERT_EQ(fetched.size(), sent.size());
  for (size_t i = 0; i < sent.size(); ++i) {
    EXPECT_EQ(fetched[i].index(), sent[i].index());
    EXPECT_TRUE(fetched[i].color() == sent[i].color()) << "frame " << sent[i].index();
    EXPECT_TRUE(fetched[i].depth() == sent[i].depth()) << "frame " << sent[i].index();
    EXPECT_EQ(fetched[i].color_xxh64(), sent[i].color_xxh64());
    EXPECT_EQ(fetched[i].depth_xxh64(), sent[i].depth_xxh64());
  }
}

TEST_F(OpsTest, MetricsCountStoredFramesBytesStreamsAndErrors) {
  StartServer();
  // The counters are per process (earlier tests count too): compare with the values before.
  const double frames0 = Metric("rgbd_upload_frames_total");
  const double bytes0 = Metric("rgbd_upload_bytes_total");
  const double streams0 = Metric("rgbd_active_streams");
  const double not_found0 = Metric("rgbd_errors_total{code=\"NOT_FOUND\"}");
  ASSERT_GE(frames0, 0);
  ASSERT_GE(not_found0, 0);

  std::string session = CreateSession(4, client_token_);
  auto frames = Frames(session, 0, 4);
  frames[3].set_depth_xxh64(frames[3].depth_xxh64() + 1);  // refused (DATA_LOSS): not counted
  auto ctx = Ctx(client_token_);
  auto stream = capture_->StreamFrames(ctx.get());
  // The server acknowledges a frame once the next one arrived (it stores one while reading the
  // next), so two go out before the first ack is read.
  ASSERT_TRUE(stream->Write(frames[0]));
  ASSERT_TRUE(stream->Write(frames[1]));
  v1::FrameAck ack;
  ASSERT_TRUE(stream->Read(&ack));
  EXPECT_EQ(Metric("rgbd_active_streams"), streams0 + 1);  // the stream is open
  for (int i = 2; i < 4; ++i) ASSERT_TRUE(stream->Write(frames[i]));
  stream->WritesDone();
  std::vector<v1::FrameAck> acks = {ack};
  while (stream->Read(&ack)) acks.push_back(ack);
  ASSERT_TRUE(stream->Finish().ok());
  ASSERT_EQ(acks.size(), 4u);
  EXPECT_EQ(acks[3].result(), v1::FrameAck::RESULT_REJECTED);

  double stored_bytes = 0;
  for (int i = 0; i < 3; ++i) stored_bytes += frames[i].color().size() + frames[i].depth().size();
  EXPECT_EQ(Metric("rgbd_upload_frames_total"), frames0 + 3);
  EXPECT_EQ(Metric("rgbd_upload_bytes_total"), bytes0 + stored_bytes);
  EXPECT_EQ(Metric("rgbd_active_streams"), streams0);

  // A failed gRPC call and a failed HTTP request, both NOT_FOUND.
  v1::GetJobRequest missing;
  missing.set_job_id("jdoesnotexist");
  v1::Job job;
  EXPECT_EQ(jobs_->GetJob(Ctx(client_token_).get(), missing, &job).error_code(), grpc::StatusCode::NOT_FOUND);
  httplib::Client http("127.0.0.1", app_->http_port());
  auto res = http.Get("/v1/jobs/jdoesnotexist", {{"Authorization", "Bearer " + client_token_}});
  ASSERT_TRUE(res);
  EXPECT_EQ(res->status, 404);
  EXPECT_EQ(Metric("rgbd_errors_total{code=\"NOT_FOUND\"}"), not_found0 + 2);
}

TEST_F(OpsTest, HealthServiceReflectionAndReadiness) {
  StartServer();
  for (const std::string service : {"", "rgbd.v1.Capture", "rgbd.v1.Jobs", "rgbd.v1.Worker"}) {
    probes::HealthCheckResponse health;
    grpc::Status status = HealthCheck(service, &health);
    ASSERT_TRUE(status.ok()) << service << ": " << status.error_message();
    EXPECT_EQ(health.status(), probes::HealthCheckResponse::SERVING) << service;
  }
  probes::HealthCheckResponse unknown;
  EXPECT_EQ(HealthCheck("no.such.Service", &unknown).error_code(), grpc::StatusCode::NOT_FOUND);

  // Reflection: ListServices names ours and the health service.
  grpc::internal::RpcMethod method("/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo",
                                   grpc::internal::RpcMethod::BIDI_STREAMING);
  auto channel = Channel();
  auto ctx = Ctx("", 10);
  std::unique_ptr<grpc::ClientReaderWriter<probes::ServerReflectionRequest, probes::ServerReflectionResponse>>
      reflection(grpc::internal::ClientReaderWriterFactory<probes::ServerReflectionRequest,
                                                           probes::ServerReflectionResponse>::Create(channel.get(),
                                                                                                     method,
                                                                                                     ctx.get()));
  probes::ServerReflectionRequest list;
  list.set_list_services("");
  ASSERT_TRUE(reflection->Write(list));
  reflection->WritesDone();
  probes::ServerReflectionResponse listed;
  ASSERT_TRUE(reflection->Read(&listed));
  std::set<std::string> names;
  for (const auto& s : listed.list_services_response().service()) names.insert(s.name());
  EXPECT_TRUE(reflection->Finish().ok());
  for (const char* name : {"rgbd.v1.Capture", "rgbd.v1.Jobs", "rgbd.v1.Worker", "grpc.health.v1.Health"}) {
    EXPECT_TRUE(names.count(name)) << name;
  }

  auto ready = Get("/readyz");
  ASSERT_TRUE(ready);
  EXPECT_EQ(ready->status, 200);
  EXPECT_EQ(ready->body, "ready\n");
  auto live = Get("/healthz");
  ASSERT_TRUE(live);
  EXPECT_EQ(live->status, 200);

  // A Watch open when the drain starts sees NOT_SERVING.
  grpc::internal::RpcMethod watch_method("/grpc.health.v1.Health/Watch", grpc::internal::RpcMethod::SERVER_STREAMING);
  probes::HealthCheckRequest watch_request;
  auto watch_ctx = Ctx("", 20);
  std::unique_ptr<grpc::ClientReader<probes::HealthCheckResponse>> watch(
      grpc::internal::ClientReaderFactory<probes::HealthCheckResponse>::Create(channel.get(), watch_method,
                                                                               watch_ctx.get(), watch_request));
  probes::HealthCheckResponse seen;
  ASSERT_TRUE(watch->Read(&seen));
  EXPECT_EQ(seen.status(), probes::HealthCheckResponse::SERVING);
  std::thread drain([&] { app_->Shutdown(); });
  ASSERT_TRUE(watch->Read(&seen));
  EXPECT_EQ(seen.status(), probes::HealthCheckResponse::NOT_SERVING);
  drain.join();
}

TEST_F(OpsTest, UnaryCallPastTheServerDeadlineIsDeadlineExceededAndTheServerRecovers) {
  ServerOptions options;
  options.calls.max_unary_call_ms = 500;
  StartServer(options);
  const double exceeded0 = Metric("rgbd_errors_total{code=\"DEADLINE_EXCEEDED\"}");
  // Another process holding SQLite's write lock keeps CreateSession waiting (busy timeout 5 s):
  // the call, sent without a client deadline, gets the server's 500 ms.
  auto lock = SqliteDb::Open((dir_ / "rgbd.db").string());
  ASSERT_TRUE(lock.ok()) << lock.status();
  ASSERT_TRUE((*lock)->Exec("BEGIN IMMEDIATE").ok());
  grpc::ClientContext no_deadline;
  no_deadline.AddMetadata("authorization", "Bearer " + client_token_);
  v1::Session session;
  grpc::Status status = capture_->CreateSession(&no_deadline, TumSessionRequest(3, "deadline-key"), &session);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::DEADLINE_EXCEEDED) << status.error_message();
  EXPECT_NE(status.error_message().find("server deadline of 500 ms"), std::string::npos) << status.error_message();
  ASSERT_TRUE((*lock)->Exec("ROLLBACK").ok());

  // Healthy afterwards: the same request (idempotent by client_key) succeeds.
  probes::HealthCheckResponse health;
  ASSERT_TRUE(HealthCheck("", &health).ok());
  EXPECT_EQ(health.status(), probes::HealthCheckResponse::SERVING);
  grpc::Status again =
      capture_->CreateSession(Ctx(client_token_).get(), TumSessionRequest(3, "deadline-key"), &session);
  ASSERT_TRUE(again.ok()) << again.error_message();
  EXPECT_FALSE(session.session_id().empty());
  EXPECT_EQ(Metric("rgbd_errors_total{code=\"DEADLINE_EXCEEDED\"}"), exceeded0 + 1);
}

TEST_F(OpsTest, StreamsPastTheServerDeadlineAreDeadlineExceeded) {
  ServerOptions options;
  options.calls.max_stream_call_ms = 800;
  StartServer(options);
  // A queued job that nobody runs: WatchJob would wait forever.
  std::string session = CreateSession(2, client_token_);
  ExpectStored(Stream(*capture_, client_token_, Frames(session, 0, 1)), 1);
  v1::CommitSessionRequest commit;
  commit.set_session_id(session);
  v1::CommitSessionResponse committed;
  ASSERT_TRUE(capture_->CommitSession(Ctx(client_token_).get(), commit, &committed).ok());
  {
    grpc::ClientContext no_deadline;
    no_deadline.AddMetadata("authorization", "Bearer " + client_token_);
    v1::WatchJobRequest watch;
    watch.set_job_id(committed.job_id());
    auto reader = jobs_->WatchJob(&no_deadline, watch);
    v1::Job job;
    ASSERT_TRUE(reader->Read(&job));
    EXPECT_EQ(job.state(), v1::JOB_STATE_QUEUED);
    while (reader->Read(&job)) {
    }
    grpc::Status status = reader->Finish();
    EXPECT_EQ(status.error_code(), grpc::StatusCode::DEADLINE_EXCEEDED) << status.error_message();
  }
  // A frame stream that stays open (idle timeout 60 s) is cut too; its stored frame stays.
  std::string open_session = CreateSession(3, client_token_);
  auto frames = Frames(open_session, 0, 2);
  {
    grpc::ClientContext no_deadline;
    no_deadline.AddMetadata("authorization", "Bearer " + client_token_);
    auto stream = capture_->StreamFrames(&no_deadline);
    ASSERT_TRUE(stream->Write(frames[0]));
    ASSERT_TRUE(stream->Write(frames[1]));  // frame 0's ack follows the next frame
    v1::FrameAck ack;
    ASSERT_TRUE(stream->Read(&ack));
    EXPECT_EQ(ack.result(), v1::FrameAck::RESULT_STORED);
    while (stream->Read(&ack)) {  // frame 1's ack may come; then the stream ends at the deadline
    }
    grpc::Status status = stream->Finish();
    EXPECT_EQ(status.error_code(), grpc::StatusCode::DEADLINE_EXCEEDED) << status.error_message();
  }
  v1::GetSessionRequest get;
  get.set_session_id(open_session);
  v1::SessionStatus stored;
  ASSERT_TRUE(capture_->GetSession(Ctx(client_token_).get(), get, &stored).ok());
  ASSERT_GE(stored.stored_size(), 1);
  EXPECT_EQ(stored.stored(0).begin(), 0);  // frame 0, acknowledged, is stored
  // The client has its status at the deadline; the handler returns once its last store is done,
  // and only then does the stream stop counting (waited for, up to 10 s).
  double active = -1;
  for (int i = 0; i < 100 && (active = Metric("rgbd_active_streams")) != 0; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  EXPECT_EQ(active, 0);
}

TEST_F(OpsTest, FullOrUnwritableDiskRefusesFramesCleanlyAndRecovers) {
  // errno the blob store's next create / write fails with (0: none).
  static std::atomic<int> write_errno{0}, create_errno{0};
  ServerOptions options;
  options.blob_store.fault = [](std::string_view op, const std::string&) {
    if (op == "write") return write_errno.load();
    if (op == "create") return create_errno.load();
    return 0;
  };
  StartServer(options);
  std::string session = CreateSession(10, client_token_);
  auto frames = Frames(session, 0, 10);
  ExpectStored(Stream(*capture_, client_token_, {frames.begin(), frames.begin() + 5}), 5);

  write_errno = ENOSPC;  // the disk is full
  auto full = Stream(*capture_, client_token_, {frames.begin() + 5, frames.begin() + 8});
  ASSERT_TRUE(full.status.ok()) << full.status.error_message();
  ASSERT_EQ(full.acks.size(), 3u);
  for (const auto& ack : full.acks) {
    EXPECT_EQ(ack.result(), v1::FrameAck::RESULT_REJECTED);
    EXPECT_EQ(ack.code(), static_cast<int>(grpc::StatusCode::RESOURCE_EXHAUSTED));
    EXPECT_NE(ack.message().find("blob store disk"), std::string::npos) << ack.message();
    EXPECT_NE(ack.message().find("No space left on device"), std::string::npos) << ack.message();
  }
  write_errno = 0;
  create_errno = EACCES;  // the data directory is not writable
  auto unwritable = Stream(*capture_, client_token_, {frames.begin() + 8, frames.begin() + 9});
  ASSERT_EQ(unwritable.acks.size(), 1u);
  EXPECT_EQ(unwritable.acks[0].code(), static_cast<int>(grpc::StatusCode::UNAVAILABLE));
  EXPECT_NE(unwritable.acks[0].message().find("Permission denied"), std::string::npos);
  auto not_ready = Get("/readyz");
  ASSERT_TRUE(not_ready);
  EXPECT_EQ(not_ready->status, 503);
  EXPECT_NE(not_ready->body.find("blob store"), std::string::npos) << not_ready->body;
  EXPECT_EQ(CountTemporaries(), 0);
  EXPECT_EQ(CountFiles("frames"), 5);

  create_errno = 0;  // space returns: the same server takes the refused frames
  auto ready = Get("/readyz");
  ASSERT_TRUE(ready);
  EXPECT_EQ(ready->status, 200);
  ExpectStored(Stream(*capture_, client_token_, {frames.begin() + 5, frames.end()}), 5);
  ExpectSameFrames(CommitAndFetch(session), frames);
  EXPECT_EQ(IntegrityCheck(), "ok");
}

TEST_F(OpsTest, DataQuotaAndFreeSpaceFloorRefuseFramesAndARestartWithRoomTakesThem) {
  const auto& tum = TumFrames(6);
  int64_t three_frames = 0;
  for (int i = 0; i < 3; ++i) three_frames += tum[i].color.size() + tum[i].depth.size();
  ServerOptions options;
  options.blob_store.max_data_bytes = three_frames;
  StartServer(options);
  std::string session = CreateSession(6, client_token_);
  auto frames = Frames(session, 0, 6);
  auto result = Stream(*capture_, client_token_, frames);
  ASSERT_TRUE(result.status.ok()) << result.status.error_message();
  ASSERT_EQ(result.acks.size(), 6u);
  for (int i = 0; i < 6; ++i) {
    const auto& ack = result.acks[i];
    if (i < 3) {
      EXPECT_EQ(ack.result(), v1::FrameAck::RESULT_STORED) << i << ": " << ack.message();
    } else {
      EXPECT_EQ(ack.result(), v1::FrameAck::RESULT_REJECTED) << i;
      EXPECT_EQ(ack.code(), static_cast<int>(grpc::StatusCode::RESOURCE_EXHAUSTED));
      EXPECT_NE(ack.message().find("max_data_bytes"), std::string::npos) << ack.message();
    }
  }

  // A free-space floor no disk can meet: every frame refused, not ready.
  ServerOptions floor;
  floor.blob_store.min_free_bytes = int64_t{1} << 62;
  Restart(floor);
  auto refused = Stream(*capture_, client_token_, {frames.begin() + 3, frames.begin() + 4});
  ASSERT_EQ(refused.acks.size(), 1u);
  EXPECT_EQ(refused.acks[0].code(), static_cast<int>(grpc::StatusCode::RESOURCE_EXHAUSTED));
  EXPECT_NE(refused.acks[0].message().find("min_free_bytes"), std::string::npos);
  auto not_ready = Get("/readyz");
  ASSERT_TRUE(not_ready);
  EXPECT_EQ(not_ready->status, 503);

  Restart({});  // room again (the default limits): the rest is taken
  ExpectStored(Stream(*capture_, client_token_, {frames.begin() + 3, frames.end()}), 3);
  ExpectSameFrames(CommitAndFetch(session), frames);
  EXPECT_EQ(IntegrityCheck(), "ok");
  EXPECT_EQ(CountTemporaries(), 0);
}

}  // namespace
}  // namespace rgbd::server::testing

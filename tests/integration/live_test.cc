// Live mode end to end (issue 13, docs/live.md) with the real rgbd-server and rgbd-worker on
// loopback and the real pipeline on the first frames of TUM fr1/rpy (depth side, no_rgb):
//
// - a live session streamed at 30 Hz: the job starts with the first frame, a preview mesh and
//   trajectory are published while the session is open (the test commits after it has seen one)
//   and decode, the job succeeds, its report.json has the per-frame lag, and its trajectory is as
//   accurate as the offline job's on the same frames (ATE within 10 %);
// - the worker killed with -9 mid-scan: the job is leased again, the new worker catches up from
//   the stored frames, and the result is as accurate;
// - the capture client (`rgbd upload --live --rate 30`) killed mid-scan: the job waits, the same
//   command run again resumes the session and the job completes; a client that never comes back
//   fails the job after the worker's --live-idle-timeout.
//
// The offline reference is a committed (not live) upload of the same frames through the same
// server and worker, so both runs decode the same JPEG colour and lossless depth.
#include <draco/compression/decode.h>
#include <draco/core/decoder_buffer.h>
#include <gtest/gtest.h>

#include <atomic>
#include <nlohmann/json.hpp>
#include <optional>
#include <thread>

#include "client/sdk/convert.h"
#include "client/sdk/jobs.h"
#include "client/sdk/upload.h"
#include "common/dataset/trajectory_io.h"
#include "common/eval/trajectory_eval.h"
#include "common/util/status_macros.h"
#include "tests/integration/client_e2e_util.h"

namespace rgbd::e2e {
namespace {

constexpr int kFrames = 60;
constexpr const char* kPipelineOptions = R"({"no_rgb": true})";

std::string ReadFile(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

// Faces of a Draco mesh file; nullopt when it does not decode.
std::optional<size_t> DracoFaces(const std::filesystem::path& path) {
  const std::string bytes = ReadFile(path);
  draco::DecoderBuffer buffer;
  buffer.Init(bytes.data(), bytes.size());
  draco::Decoder decoder;
  auto mesh = decoder.DecodeMeshFromBuffer(&buffer);
  if (!mesh.ok()) return std::nullopt;
  return mesh.value()->num_faces();
}

// ATE RMSE (metres) of a TUM trajectory file against the sample's ground truth.
absl::StatusOr<double> Ate(const std::filesystem::path& trajectory) {
  auto truth = ReadTumTrajectory(TumDir() + "/groundtruth.txt");
  if (!truth.ok()) return truth.status();
  auto estimate = ReadTumTrajectory(trajectory.string());
  if (!estimate.ok()) return estimate.status();
  auto evaluation = EvaluateTrajectory(*truth, *estimate);
  if (!evaluation.ok()) return evaluation.status();
  return evaluation->ate.rmse;
}

class LiveTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = FreshDir(::testing::UnitTest::GetInstance()->current_test_info()->name());
    server_ = std::make_unique<ServerProcess>(dir_);
    client_token_ = server_->Token("client", "client");
    worker_token_ = server_->Token("worker", "worker");
    // A short lease, so a killed worker's job is leased again within seconds.
    ASSERT_TRUE(server_->Start({"--workers", "0", "--lease-ms", "1500", "--max-attempts", "3"})) << server_->Log();
    client::ChannelOptions channel;
    channel.server = server_->grpc();
    channel.token = client_token_;
    connection_ = std::make_unique<client::Connection>(*client::Connection::Open(channel));
    jobs_ = std::make_unique<client::JobsClient>(*connection_);
  }
  void TearDown() override {
    workers_.clear();
    server_.reset();
    if (!HasFailure()) std::filesystem::remove_all(dir_);
  }

  Process& StartWorker(const std::string& id, const std::vector<std::string>& extra = {}) {
    workers_.push_back(std::make_unique<Process>());
    std::vector<std::string> argv = {Bin("rgbd-worker"),
                                     "--server",
                                     server_->grpc(),
                                     "--token",
                                     worker_token_,
                                     "--worker-id",
                                     id,
                                     "--threads",
                                     "2",
                                     "--lease-wait-ms",
                                     "500",
                                     "--heartbeat-ms",
                                     "250",
                                     "--preview-interval",
                                     "1",
                                     "--scratch",
                                     (dir_ / ("scratch-" + id)).string()};
    argv.insert(argv.end(), extra.begin(), extra.end());
    // The worker logs to stdout: into its log file too, so a pipe nobody reads never blocks it.
    const std::string log = (dir_ / ("worker-" + id + ".log")).string();
    argv.insert(argv.begin(), {"/bin/sh", "-c", "log=$1; shift; exec \"$@\" >>\"$log\" 2>&1", "sh", log});
    const bool started = workers_.back()->Start(argv, log);
    EXPECT_TRUE(started);
    return *workers_.back();
  }

  client::UploadOptions Options(const std::string& name, bool live, double rate_hz) const {
    client::UploadOptions options;
    options.dataset.max_frames = kFrames;
    options.name = name;
    options.live = live;
    options.rate_hz = rate_hz;
    options.pipeline_options_json = kPipelineOptions;
    return options;
  }

  // The id of the job named `name` once it exists (a live job exists from its first frame).
  std::string WaitForJobNamed(const std::string& name, double timeout_s = 60) {
    const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    while (std::chrono::steady_clock::now() < until) {
      auto jobs = jobs_->ListJobs(100);
      if (jobs.ok()) {
        for (const v1::Job& job : *jobs) {
          if (job.name() == name) return job.job_id();
        }
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    return "";
  }

  // Polls the job until `done` says so or `timeout_s` passes; returns the last version seen.
  v1::Job WaitFor(const std::string& job_id, const std::function<bool(const v1::Job&)>& done, double timeout_s) {
    const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    v1::Job last;
    while (std::chrono::steady_clock::now() < until) {
      auto job = jobs_->GetJob(job_id);
      if (job.ok()) {
        last = *job;
        if (done(last)) break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    return last;
  }
  static bool Ended(const v1::Job& job) {
    return job.state() != v1::JOB_STATE_QUEUED && job.state() != v1::JOB_STATE_RUNNING;
  }
  v1::Job WaitForEnd(const std::string& job_id, double timeout_s = 180) { return WaitFor(job_id, Ended, timeout_s); }

  bool SessionCommitted(const std::string& session_id) {
    auto stub = v1::Capture::NewStub(connection_->channel());
    v1::GetSessionRequest request;
    request.set_session_id(session_id);
    v1::SessionStatus status;
    auto context = connection_->NewContext(std::chrono::seconds(10));
    return stub->GetSession(context.get(), request, &status).ok() && status.session().committed();
  }

  // ATE of a succeeded job's trajectory.txt.
  double JobAte(const std::string& job_id) {
    const std::filesystem::path out = dir_ / ("fetched-" + job_id);
    client::FetchOptions options;
    options.only = {"trajectory.txt", "report.json"};
    auto fetched = jobs_->Fetch(job_id, out.string(), options);
    EXPECT_TRUE(fetched.ok()) << fetched.status();
    auto ate = Ate(out / "trajectory.txt");
    EXPECT_TRUE(ate.ok()) << ate.status();
    return ate.ok() ? *ate : 1e9;
  }

  // The offline reference: a committed upload of the same frames, run once for all the tests (the
  // pipeline is deterministic, whichever server runs it).
  double OfflineAte() {
    static std::optional<double> ate;
    if (!ate) ate = RunOffline();
    return *ate;
  }
  double RunOffline() {
    auto uploaded = client::Upload(*connection_, TumDir(), Options("offline", false, 0.0));
    EXPECT_TRUE(uploaded.ok()) << uploaded.status();
    if (!uploaded.ok()) return 1e9;
    const v1::Job job = WaitForEnd(uploaded->job_id);
    EXPECT_EQ(job.state(), v1::JOB_STATE_SUCCEEDED) << job.error();
    EXPECT_FALSE(job.has_live()) << "a committed session's job is not live";
    return JobAte(uploaded->job_id);
  }

  std::filesystem::path dir_;
  std::unique_ptr<ServerProcess> server_;
  std::string client_token_;
  std::string worker_token_;
  std::unique_ptr<client::Connection> connection_;
  std::unique_ptr<client::JobsClient> jobs_;
  std::vector<std::unique_ptr<Process>> workers_;
};

// Streams the first kFrames frames into a new live session at `rate_hz` (the way `rgbd upload
// --live --rate` does, but without committing: the test commits once it has seen a preview, so
// "a preview exists before the commit" does not depend on how fast this machine is).
class LiveStreamer {
 public:
  LiveStreamer(const client::Connection& connection, const std::string& name, double rate_hz, int frames = kFrames)
      : connection_(connection), stub_(v1::Capture::NewStub(connection.channel())) {
    DatasetOptions dataset_options;
    dataset_options.max_frames = frames;
    auto dataset = Dataset::Open(TumDir(), dataset_options);
    if (!dataset.ok()) {
      status_ = dataset.status();
      return;
    }
    v1::CreateSessionRequest create;
    create.set_name(name);
    *create.mutable_calibration() = client::ToProto(dataset->calibration());
    create.set_expected_frames(static_cast<int>(dataset->size()));
    create.set_color_codec(v1::COLOR_CODEC_JPEG);
    create.set_depth_codec(static_cast<v1::DepthCodec>(codec::kDefaultDepthCodec));
    create.set_pipeline_options_json(kPipelineOptions);
    create.set_live(true);
    v1::Session session;
    auto context = connection_.NewContext(std::chrono::seconds(30));
    status_ = client::FromGrpc(stub_->CreateSession(context.get(), create, &session));
    session_id_ = session.session_id();
    if (status_.ok())
      thread_ = std::thread([this, dataset = *std::move(dataset), rate_hz] { Stream(dataset, rate_hz); });
  }
  ~LiveStreamer() { Join().IgnoreError(); }
  // Waits for the last acknowledgement; the stream's status.
  absl::Status Join() {
    if (thread_.joinable()) thread_.join();
    return status_;
  }
  absl::StatusOr<std::string> Commit() {
    v1::CommitSessionRequest request;
    request.set_session_id(session_id_);
    v1::CommitSessionResponse response;
    auto context = connection_.NewContext(std::chrono::seconds(30));
    RETURN_IF_ERROR(client::FromGrpc(stub_->CommitSession(context.get(), request, &response)));
    return response.job_id();
  }
  const std::string& session_id() const { return session_id_; }
  int acknowledged() const { return acknowledged_.load(); }

 private:
  void Stream(const Dataset& dataset, double rate_hz) {
    auto context = connection_.NewContext(std::chrono::milliseconds(0));
    auto stream = stub_->StreamFrames(context.get());
    std::thread acks([&] {
      v1::FrameAck ack;
      while (stream->Read(&ack)) {
        if (ack.result() != v1::FrameAck::RESULT_REJECTED) ++acknowledged_;
      }
    });
    client::UploadOptions options;
    const auto start = std::chrono::steady_clock::now();
    for (size_t i = 0; i < dataset.size() && status_.ok(); ++i) {
      auto frame = dataset.LoadFrame(i);
      auto encoded = frame.ok() ? client::EncodeFrame(*frame, static_cast<int>(i), options) : frame.status();
      if (!encoded.ok()) {
        status_ = encoded.status();
        break;
      }
      encoded->set_session_id(session_id_);
      std::this_thread::sleep_until(start + std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                                                std::chrono::duration<double>(i / rate_hz)));
      if (!stream->Write(*encoded)) break;
    }
    stream->WritesDone();
    acks.join();
    const absl::Status finished = client::FromGrpc(stream->Finish());
    if (status_.ok()) status_ = finished;
  }

  const client::Connection& connection_;
  std::unique_ptr<v1::Capture::Stub> stub_;
  absl::Status status_;
  std::string session_id_;
  std::atomic<int> acknowledged_{0};
  std::thread thread_;
};

TEST_F(LiveTest, LiveUploadAt30HzPublishesPreviewsAndMatchesTheOfflineRun) {
  StartWorker("w1");
  const double offline_ate = OfflineAte();

  LiveStreamer streamer(*connection_, "live", 30.0);
  const std::string job_id = WaitForJobNamed("live");
  ASSERT_FALSE(job_id.empty()) << "the live job did not start with the first frames";

  // A preview while the session is open: its mesh and trajectory decode.
  std::optional<size_t> preview_faces;
  size_t preview_poses = 0;
  const v1::Job previewed = WaitFor(
      job_id,
      [&](const v1::Job& job) {
        if (job.live().preview_sequence() < 1) return Ended(job);
        const std::filesystem::path dir = dir_ / "preview";
        client::FetchOptions options;
        options.only = {"preview_mesh.drc", "preview_trajectory.txt", "preview.json"};
        options.max_retries = 1;
        auto fetched = jobs_->Fetch(job_id, dir.string(), options);
        if (!fetched.ok() || fetched->artifacts.size() < 3) return false;  // replaced meanwhile: again
        preview_faces = DracoFaces(dir / "preview_mesh.drc");
        auto poses = ReadTumTrajectory((dir / "preview_trajectory.txt").string());
        preview_poses = poses.ok() ? poses->size() : 0;
        return true;
      },
      120);
  EXPECT_FALSE(SessionCommitted(streamer.session_id()));
  ASSERT_GE(previewed.live().preview_sequence(), 1) << "no preview while the session was open";
  ASSERT_TRUE(preview_faces.has_value()) << "preview_mesh.drc does not decode";
  EXPECT_GT(*preview_faces, 0u);
  EXPECT_GT(preview_poses, 0u);
  EXPECT_LE(preview_poses, static_cast<size_t>(kFrames));

  ASSERT_TRUE(streamer.Join().ok()) << streamer.Join();
  EXPECT_EQ(streamer.acknowledged(), kFrames);
  auto committed = streamer.Commit();
  ASSERT_TRUE(committed.ok()) << committed.status();
  EXPECT_EQ(*committed, job_id);

  const v1::Job done = WaitForEnd(job_id);
  ASSERT_EQ(done.state(), v1::JOB_STATE_SUCCEEDED) << done.error() << "\n" << server_->Log();
  EXPECT_EQ(done.frames(), kFrames);
  EXPECT_EQ(done.live().frames_processed(), kFrames);
  EXPECT_TRUE(done.live().sequence_complete());
  const double live_ate = JobAte(job_id);
  const nlohmann::json report = nlohmann::json::parse(ReadFile(dir_ / ("fetched-" + job_id) / "report.json"));
  ASSERT_TRUE(report.contains("live")) << report.dump();
  EXPECT_EQ(report["live"]["frames_processed"], kFrames);
  EXPECT_GE(report["live"]["previews"].get<int>(), 1);
  std::printf("live: ATE %.4f m (offline %.4f m), lag p50 %.3f s p90 %.3f s max %.3f s, %d previews\n", live_ate,
              offline_ate, report["live"]["lag_p50_s"].get<double>(), report["live"]["lag_p90_s"].get<double>(),
              report["live"]["lag_max_s"].get<double>(), report["live"]["previews"].get<int>());
  EXPECT_LE(live_ate, 1.10 * offline_ate);
}

TEST_F(LiveTest, AWorkerKilledMidScanIsReplacedAndTheResultMatchesTheOfflineRun) {
  Process& first = StartWorker("w1");
  const double offline_ate = OfflineAte();

  // The session stays open until after the kill and the catch-up, so the kill is mid-scan
  // whatever this machine's speed.
  LiveStreamer streamer(*connection_, "live-kill", 30.0);
  const std::string job_id = WaitForJobNamed("live-kill");
  ASSERT_FALSE(job_id.empty());
  const v1::Job tracking = WaitFor(
      job_id, [](const v1::Job& j) { return j.live().frames_processed() >= 10; }, 120);
  ASSERT_GE(tracking.live().frames_processed(), 10);
  first.Kill(SIGKILL);
  StartWorker("w2");
  // The new worker gets the job once the lease expires and catches up from the stored frames.
  const v1::Job caught_up = WaitFor(
      job_id, [](const v1::Job& j) { return j.worker() == "w2" && j.live().frames_processed() >= 20; }, 120);
  EXPECT_EQ(caught_up.worker(), "w2");
  EXPECT_GE(caught_up.live().frames_processed(), 20);
  EXPECT_FALSE(SessionCommitted(streamer.session_id()));
  ASSERT_TRUE(streamer.Join().ok()) << streamer.Join();
  auto committed = streamer.Commit();
  ASSERT_TRUE(committed.ok()) << committed.status();

  const v1::Job done = WaitForEnd(job_id);
  ASSERT_EQ(done.state(), v1::JOB_STATE_SUCCEEDED) << done.error() << "\n" << server_->Log();
  EXPECT_EQ(done.attempts(), 2);
  EXPECT_EQ(done.worker(), "w2");
  EXPECT_EQ(done.live().frames_processed(), kFrames);
  const double live_ate = JobAte(job_id);
  std::printf("killed worker: ATE %.4f m (offline %.4f m)\n", live_ate, offline_ate);
  EXPECT_LE(live_ate, 1.10 * offline_ate);
}

TEST_F(LiveTest, TheJobWaitsForACaptureClientThatDisconnectedAndResumes) {
  StartWorker("w1");
  const std::vector<std::string> upload = {
      Bin("rgbd"),  "upload", TumDir(),      "--live",  "--rate", "30",       "--max-frames",  std::to_string(kFrames),
      "--no-rgb",   "--name", "live-resume", "--quiet", "--json", "--server", server_->grpc(), "--token",
      client_token_};
  auto client = std::make_unique<Process>();
  ASSERT_TRUE(client->Start(upload, (dir_ / "client.log").string()));
  const std::string job_id = WaitForJobNamed("live-resume");
  ASSERT_FALSE(job_id.empty());
  // `rgbd watch --preview` follows the job to its end and keeps the newest preview.
  const std::filesystem::path previews = dir_ / "watched";
  Process watch;
  ASSERT_TRUE(watch.Start({Bin("rgbd"), "watch", job_id, "--preview", previews.string(), "--quiet", "--json",
                           "--server", server_->grpc(), "--token", client_token_},
                          (dir_ / "watch.log").string()));
  const v1::Job partial = WaitFor(
      job_id, [](const v1::Job& j) { return j.live().frames_received() >= 15; }, 60);
  client->Kill(SIGKILL);  // the capture client goes away mid-scan
  ASSERT_GE(partial.live().frames_received(), 15);

  // The worker catches up with what arrived and waits (2 s here; --live-idle-timeout is 120 s).
  std::this_thread::sleep_for(std::chrono::seconds(2));
  const v1::Job waiting = *jobs_->GetJob(job_id);
  EXPECT_EQ(waiting.state(), v1::JOB_STATE_RUNNING) << waiting.error();
  EXPECT_LT(waiting.live().frames_received(), kFrames);
  EXPECT_FALSE(waiting.live().sequence_complete());

  // The same command again resumes the session and commits it.
  RunResult resumed = RunProgram(upload, (dir_ / "client.log").string());
  ASSERT_EQ(resumed.code, 0) << ReadFile(dir_ / "client.log");
  const nlohmann::json result = nlohmann::json::parse(resumed.out);
  EXPECT_EQ(result.at("job"), job_id);
  EXPECT_TRUE(result.at("resumed").get<bool>());
  EXPECT_GT(result.at("frames_already_stored").get<int>(), 0);

  const v1::Job done = WaitForEnd(job_id);
  ASSERT_EQ(done.state(), v1::JOB_STATE_SUCCEEDED) << done.error() << "\n" << server_->Log();
  EXPECT_EQ(done.attempts(), 1) << "the worker waited; the job was not leased again";
  EXPECT_EQ(done.live().frames_processed(), kFrames);

  const std::string watched = watch.ReadAll();
  EXPECT_EQ(watch.Wait(), 0) << ReadFile(dir_ / "watch.log");
  EXPECT_EQ(nlohmann::json::parse(watched).at("state"), "succeeded");
  const nlohmann::json index = nlohmann::json::parse(ReadFile(previews / "preview.json"), nullptr, false);
  ASSERT_TRUE(index.is_object()) << "rgbd watch --preview kept no preview.json";
  EXPECT_GE(index.value("sequence", 0), 1);
  EXPECT_TRUE(DracoFaces(previews / "preview_mesh.drc").has_value());
}

TEST_F(LiveTest, AClientThatDoesNotComeBackFailsTheJobAfterTheIdleTimeout) {
  StartWorker("w1", {"--live-idle-timeout", "2"});
  LiveStreamer streamer(*connection_, "live-abandoned", 30.0, 10);
  ASSERT_TRUE(streamer.Join().ok()) << streamer.Join();  // 10 frames, never committed
  const std::string job_id = WaitForJobNamed("live-abandoned");
  ASSERT_FALSE(job_id.empty());
  const v1::Job done = WaitForEnd(job_id, 120);
  EXPECT_EQ(done.state(), v1::JOB_STATE_FAILED);
  EXPECT_NE(done.error().find("no frame for"), std::string::npos) << done.error();
  EXPECT_EQ(done.attempts(), 1) << "an abandoned scan is not retried";
  EXPECT_EQ(done.live().frames_processed(), 10);
  EXPECT_FALSE(SessionCommitted(streamer.session_id()));
}

}  // namespace
}  // namespace rgbd::e2e

// libFuzzer target: the server's proto-to-domain conversion of untrusted client
// and worker messages (issue 11). The first byte picks the message; the rest is
// parsed as its wire bytes:
//   0: rgbd.v1.Frame -> FrameIngestor::Prepare against small sessions of every
//   codec pair (with
//      bit 7 of the first byte set the payload checksums are fixed up first, so
//      the input reaches the depth and colour decoders instead of stopping at
//      DATA_LOSS)
//   1: rgbd.v1.CreateSessionRequest -> SessionFromProto (the checks of
//   CreateSession) 2: rgbd.v1.HeartbeatRequest -> FromProto(HeartbeatRequest)
//   and a queue heartbeat
// Invariants checked: accepted sessions have sizes in 1..16384 and known
// codecs; a prepared frame carries exactly the payload bytes; nothing crashes
// or reads out of bounds (ASan, UBSan). Build and run:
// server/fuzz/CMakeLists.txt.
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "common/codec/frame_codec.h"
#include "common/codec/frame_codec_cv.h"
#include "proto/rgbd/v1/rgbd.pb.h"
#include "server/api/convert.h"
#include "server/api/ingest.h"
#include "server/queue/job_queue.h"
#include "server/store/blob_store.h"
#include "server/store/metadata_store.h"
#include "server/store/schema.h"

namespace rgbd::server {
namespace {

constexpr int kWidth = 8, kHeight = 6;

void WriteSeeds(const std::string& dir, const std::string& png, const cv::Mat& bgr, const cv::Mat& depth);

struct Env {
  SystemClock clock;
  std::unique_ptr<SqliteDb> db;
  std::unique_ptr<MetadataStore> store;
  std::unique_ptr<BlobStore> blobs;
  std::unique_ptr<JobQueue> queue;
  std::unique_ptr<FrameIngestor> ingestor;
  std::vector<SessionRecord> sessions;  // one per (colour codec, depth codec)
  std::string job_id, lease_id;

  Env() {
    db = std::move(*SqliteDb::Open(":memory:"));
    if (!db->Migrate(ServerMigrations()).ok()) std::abort();
    store = NewSqliteMetadataStore(db.get(), &clock);
    const auto dir = std::filesystem::temp_directory_path() / ("rgbd_fuzz_" + std::to_string(::getpid()));
    blobs = std::move(*NewFileBlobStore(dir.string()));
    queue = NewSqliteJobQueue(db.get(), &clock, QueueOptions{});
    ingestor = std::make_unique<FrameIngestor>(store.get(), blobs.get(), queue.get(), IngestLimits{});
    int n = 0;
    for (int color : {1, 2}) {
      for (int depth : {1, 2, 3}) {
        SessionRecord s;
        s.id = "s-fuzz" + std::to_string(n++);
        s.owner = 1;
        s.expected_frames = 4;
        s.color_codec = color;
        s.depth_codec = depth;
        s.color_width = s.depth_width = kWidth;
        s.color_height = s.depth_height = kHeight;
        if (!store->CreateSession(s).ok()) std::abort();
        sessions.push_back(s);
      }
    }
    // A stored frame, so duplicates and conflicts are reachable.
    cv::Mat bgr(kHeight, kWidth, CV_8UC3, cv::Scalar(10, 20, 30));
    cv::Mat depth(kHeight, kWidth, CV_16UC1, cv::Scalar(1234));
    const std::string color_bytes = *codec::EncodeColor(codec::ColorCodec::kPng, bgr, 90);
    const std::string depth_bytes = *codec::EncodeDepthImage(codec::DepthCodec::kRvl, depth);
    FrameView view;
    view.index = 0;
    view.color = color_bytes;
    view.depth = depth_bytes;
    view.color_xxh64 = codec::Xxh64(color_bytes);
    view.depth_xxh64 = codec::Xxh64(depth_bytes);
    if (ingestor->Ingest(sessions[3], view).outcome != IngestOutcome::kStored) std::abort();
    if (const char* seeds = std::getenv("RGBD_FUZZ_WRITE_SEEDS")) WriteSeeds(seeds, color_bytes, bgr, depth);
    job_id = "j-fuzz";
    if (!queue->Enqueue({job_id, sessions[0].id, 1, "fuzz", 1}).ok()) std::abort();
    auto lease = queue->TryLease("fuzzer");
    if (!lease.ok() || !lease->has_value()) std::abort();
    lease_id = (*lease)->lease_id;
  }
};

// Seeds for the committed corpus (RGBD_FUZZ_WRITE_SEEDS=DIR): valid frames of
// every codec pair, a valid CreateSessionRequest, a heartbeat. Written once, by
// hand: `RGBD_FUZZ_WRITE_SEEDS=dir proto_request_fuzzer -runs=0`.
void WriteSeed(const std::string& dir, const std::string& name, uint8_t selector, uint8_t second,
               const google::protobuf::Message& message) {
  std::string bytes;
  bytes.push_back(static_cast<char>(selector));
  bytes.push_back(static_cast<char>(second));
  bytes += message.SerializeAsString();
  std::ofstream(dir + "/" + name, std::ios::binary) << bytes;
}

void WriteSeeds(const std::string& dir, const std::string& png, const cv::Mat& bgr, const cv::Mat& depth) {
  std::filesystem::create_directories(dir);
  const std::string jpeg = *codec::EncodeColor(codec::ColorCodec::kJpeg, bgr, 90);
  int n = 0;
  for (int color = 1; color <= 2; ++color) {
    for (int depth_codec = 1; depth_codec <= 3; ++depth_codec) {
      v1::Frame frame;
      frame.set_index(1);
      frame.set_color(color == 1 ? jpeg : png);
      frame.set_depth(*codec::EncodeDepthImage(static_cast<codec::DepthCodec>(depth_codec), depth));
      frame.set_color_xxh64(codec::Xxh64(frame.color()));
      frame.set_depth_xxh64(codec::Xxh64(frame.depth()));
      WriteSeed(dir, "frame_" + std::to_string(color) + "_" + std::to_string(depth_codec), 0x80,
                static_cast<uint8_t>(n++), frame);
    }
  }
  v1::CreateSessionRequest create;
  auto* c = create.mutable_calibration()->mutable_color();
  c->set_width(640);
  c->set_height(480);
  c->set_fx(517.3);
  c->set_fy(516.5);
  auto* d = create.mutable_calibration()->mutable_depth();
  d->set_width(320);
  d->set_height(240);
  create.set_expected_frames(100);
  create.set_color_codec(v1::COLOR_CODEC_JPEG);
  create.set_depth_codec(v1::DEPTH_CODEC_ZSTD_DELTA);
  create.set_client_key("key");
  create.set_pipeline_options_json("{\"every\": 2}");
  WriteSeed(dir, "create_session", 1, 0, create);
  v1::HeartbeatRequest heartbeat;
  heartbeat.set_job_id("j-fuzz");
  heartbeat.set_stage("odometry");
  heartbeat.set_stage_progress(0.5);
  heartbeat.set_progress(0.25);
  auto* stage = heartbeat.add_stages();
  stage->set_name("odometry");
  stage->set_fraction(0.5);
  stage->set_seconds(3.0);
  WriteSeed(dir, "heartbeat", 2, 1, heartbeat);
}

Env& Shared() {
  static Env* env = new Env();
  return *env;
}

}  // namespace
}  // namespace rgbd::server

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace rgbd::server;
  if (size < 2) return 0;
  Env& env = Shared();
  const uint8_t selector = data[0];
  const uint8_t* body = data + 2;
  const int body_size = static_cast<int>(size - 2);
  switch (selector % 3) {
    case 0: {
      rgbd::v1::Frame frame;
      if (!frame.ParseFromArray(body, body_size)) return 0;
      if (selector & 0x80) {
        frame.set_color_xxh64(rgbd::codec::Xxh64(frame.color()));
        frame.set_depth_xxh64(rgbd::codec::Xxh64(frame.depth()));
      }
      const SessionRecord& session = env.sessions[data[1] % env.sessions.size()];
      FrameView view;
      view.index = frame.index();
      view.color_timestamp = frame.color_timestamp();
      view.depth_timestamp = frame.depth_timestamp();
      view.color = frame.color();
      view.depth = frame.depth();
      view.color_xxh64 = frame.color_xxh64();
      view.depth_xxh64 = frame.depth_xxh64();
      FrameIngestor::PreparedFrame prepared;
      auto done = env.ingestor->Prepare(session, view, &prepared);
      if (!done) {
        // Accepted for storing: the blob is exactly colour then depth, within the
        // limits.
        if (prepared.content != frame.color() + frame.depth()) std::abort();
        if (frame.index() < 0 || frame.index() >= session.expected_frames) std::abort();
      } else if (done->outcome == IngestOutcome::kRejected && done->status.ok()) {
        std::abort();  // a refusal always says why
      }
      break;
    }
    case 1: {
      rgbd::v1::CreateSessionRequest request;
      if (!request.ParseFromArray(body, body_size)) return 0;
      auto session = SessionFromProto(request, 100000, 1);
      if (session.ok()) {
        auto ok_size = [](int v) { return v >= 1 && v <= 16384; };
        if (!ok_size(session->color_width) || !ok_size(session->color_height) || !ok_size(session->depth_width) ||
            !ok_size(session->depth_height) || session->expected_frames < 1 || session->color_codec < 1 ||
            session->color_codec > 2 || session->depth_codec < 1 || session->depth_codec > 3) {
          std::abort();
        }
      }
      break;
    }
    case 2: {
      rgbd::v1::HeartbeatRequest request;
      if (!request.ParseFromArray(body, body_size)) return 0;
      ProgressUpdate update = FromProto(request);
      // What is stored must serialize into a Job that a client can parse (valid UTF-8 names).
      {
        rgbd::v1::Job job;
        job.set_stage(update.stage);
        for (const auto& stage : update.stages) job.add_stages()->set_name(stage.name);
        rgbd::v1::Job parsed;
        if (!parsed.ParseFromString(job.SerializeAsString())) std::abort();
      }
      // Against the live lease (every few inputs) or the fuzzed ids; both must
      // just answer.
      const bool live = data[1] & 1;
      auto result =
          env.queue->Heartbeat(live ? env.job_id : request.job_id(), live ? env.lease_id : request.lease_id(), update);
      if (result.ok() && live) {
        auto job = env.queue->Get(env.job_id);
        if (!job.ok() || !job->has_value()) std::abort();
        if ((*job)->progress < 0.0 || (*job)->progress > 1.0) std::abort();
      }
      break;
    }
  }
  return 0;
}

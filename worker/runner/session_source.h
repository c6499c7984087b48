// A FrameSource over a leased job's session: the frames are streamed from the server
// (Worker.FetchFrames) into the scratch folder, checked against their XXH64, and decoded on
// demand with the session's codecs (common/codec/frame_codec_cv.h), so memory stays bounded by one
// frame whatever the session's length.
//
// A committed session is streamed whole before Open() returns. A live session (issue 13,
// docs/live.md) is followed by a background thread while the pipeline runs: Open() returns at
// once, frames become available as they arrive, WaitForFrame() blocks until the next one is there
// or the session is committed without it. A worker that leases a live job mid-scan (its previous
// worker died) gets the stored frames at once and then follows, so it catches up by itself.
#pragma once

#include <chrono>
#include <condition_variable>
#include <functional>
#include <memory>
#include <mutex>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "absl/status/statusor.h"
#include "client/sdk/channel.h"
#include "rgbd/v1/rgbd.grpc.pb.h"
#include "worker/pipeline/pipeline.h"

namespace rgbd::runner {

struct SessionSourceOptions {
  // Reconnections after a dropped stream; for a live session the count restarts whenever frames
  // came through.
  int max_retries = 5;
  // Live: how long the source waits for the next frame while the session is not committed (the
  // capture client disconnected and may resume) before WaitForFrame fails with
  // FAILED_PRECONDITION. 0 = forever.
  std::chrono::milliseconds live_idle_timeout{std::chrono::minutes(2)};
  // Polled while waiting: true = give up (the job was canceled or its lease lost); WaitForFrame
  // then fails with CANCELLED.
  std::function<bool()> stop;
};

// Where a live source stands; what the runner sends as v1::LiveProgress.
struct LiveSourceStats {
  int frames_received = 0;
  int frames_processed = 0;
  int newest_processed_index = -1;        // session index
  double newest_processed_timestamp = 0;  // capture time, seconds
  double lag_seconds = 0;                 // age of the oldest received frame not yet processed
  double max_lag_seconds = 0;             // largest lag of a processed frame so far
  bool complete = false;                  // the session is committed and every frame arrived
};

class SessionFrameSource : public FrameSource {
 public:
  // Streams the leased job's session into `scratch_dir` (created); see the file comment. Fails
  // with kDataLoss on a checksum mismatch, and with kInvalidArgument when the session's
  // calibration or codecs are unusable or a committed session has no frames.
  static absl::StatusOr<std::unique_ptr<SessionFrameSource>> Open(const client::Connection& connection,
                                                                  const v1::LeaseJobResponse& lease,
                                                                  const std::string& scratch_dir,
                                                                  SessionSourceOptions options);
  // Open() with the default options and `max_retries`.
  static absl::StatusOr<std::unique_ptr<SessionFrameSource>> Fetch(const client::Connection& connection,
                                                                   const v1::LeaseJobResponse& lease,
                                                                   const std::string& scratch_dir, int max_retries = 5);
  ~SessionFrameSource() override;

  const RgbdCalibration& calibration() const override { return calibration_; }
  // The frames received so far (all of them once the session is complete).
  size_t size() const override;
  // True once frame `index` is here; false when the session is complete without it. Fails when
  // the stream failed for good (checksum, lease lost), after live_idle_timeout without a frame,
  // or when options.stop() says so.
  absl::StatusOr<bool> WaitForFrame(size_t index) override;
  // Decodes the frame at position `index` (0-based: the session's index order for a committed
  // session, the arrival order for a live one, which is the index order of a client streaming in
  // order). Fails with kDataLoss when a payload does not decode to the session's image sizes.
  absl::StatusOr<RgbdFrame> LoadFrame(size_t index) override;

  bool live() const override { return live_; }
  // Live bookkeeping: the pipeline has tracked frames [0, frames). Records each newly processed
  // frame's latency (arrival at this worker to processed).
  void MarkProcessed(size_t frames);
  LiveSourceStats Stats() const;
  // Seconds from arrival to processed, per frame processed so far (MarkProcessed).
  std::vector<double> Latencies() const;
  int64_t bytes() const;

 private:
  using Clock = std::chrono::steady_clock;
  struct Record {
    int session_index = 0;
    double color_timestamp = 0.0;
    double depth_timestamp = 0.0;
    std::string color_path;
    std::string depth_path;
    Clock::time_point arrived;
  };
  SessionFrameSource() = default;
  // Streams frames (follow = live) into the scratch folder until the stream ends, resuming a
  // dropped stream after the frames received; returns OK once the server ended it normally.
  absl::Status Stream();
  // Checks and writes one streamed frame, then makes it available.
  absl::Status Receive(const v1::Frame& frame);
  void Finish(absl::Status status);

  const client::Connection* connection_ = nullptr;
  v1::LeaseJobResponse lease_;
  SessionSourceOptions options_;
  std::string frames_dir_;
  RgbdCalibration calibration_;
  v1::ColorCodec color_codec_ = v1::COLOR_CODEC_JPEG;
  v1::DepthCodec depth_codec_ = v1::DEPTH_CODEC_RVL;
  bool live_ = false;

  mutable std::mutex mutex_;
  std::condition_variable changed_;
  std::vector<Record> records_;                   // guarded by mutex_
  std::set<int> received_;                        // session indices, guarded by mutex_
  int64_t bytes_ = 0;                             // guarded by mutex_
  bool complete_ = false;                         // guarded by mutex_: the stream ended (status_ says how)
  absl::Status status_;                           // guarded by mutex_
  Clock::time_point last_arrival_;                // guarded by mutex_
  size_t processed_ = 0;                          // guarded by mutex_
  std::vector<double> latencies_;                 // guarded by mutex_
  std::unique_ptr<grpc::ClientContext> context_;  // the running stream's, guarded by mutex_
  bool closing_ = false;                          // guarded by mutex_
  std::thread follower_;
};

}  // namespace rgbd::runner

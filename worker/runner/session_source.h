// A FrameSource over a leased job's session: the frames are streamed from the server
// (Worker.FetchFrames) into the scratch folder once, checked against their XXH64, and decoded on
// demand with the session's codecs (common/codec/frame_codec_cv.h), so memory stays bounded by one
// frame whatever the session's length.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "client/sdk/channel.h"
#include "rgbd/v1/rgbd.grpc.pb.h"
#include "worker/pipeline/pipeline.h"

namespace rgbd::runner {

class SessionFrameSource : public FrameSource {
 public:
  // Streams every stored frame of the leased job's session into `scratch_dir` (created). A live
  // session is followed until it commits. A dropped stream is resumed after the last frame
  // received, up to `max_retries` times. Fails with kDataLoss on a checksum mismatch, and with
  // kInvalidArgument when the session's calibration is unusable or it has no frames.
  static absl::StatusOr<std::unique_ptr<SessionFrameSource>> Fetch(const client::Connection& connection,
                                                                   const v1::LeaseJobResponse& lease,
                                                                   const std::string& scratch_dir,
                                                                   int max_retries = 5);

  const RgbdCalibration& calibration() const override { return calibration_; }
  size_t size() const override { return records_.size(); }
  // Decodes the frame at position `index` (0-based, in the session's index order). Fails with
  // kDataLoss when a payload does not decode to the session's image sizes.
  absl::StatusOr<RgbdFrame> LoadFrame(size_t index) override;

  int64_t bytes() const { return bytes_; }

 private:
  struct Record {
    int session_index = 0;
    double color_timestamp = 0.0;
    double depth_timestamp = 0.0;
    std::string color_path;
    std::string depth_path;
  };
  RgbdCalibration calibration_;
  v1::ColorCodec color_codec_ = v1::COLOR_CODEC_JPEG;
  v1::DepthCodec depth_codec_ = v1::DEPTH_CODEC_RVL;
  std::vector<Record> records_;
  int64_t bytes_ = 0;
};

}  // namespace rgbd::runner

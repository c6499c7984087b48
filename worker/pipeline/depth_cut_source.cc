#include "worker/pipeline/depth_cut_source.h"

#include <cmath>
#include <opencv2/core.hpp>

#include "common/util/status_macros.h"
#include "worker/depth/depth_registration.h"

namespace rgbd {

std::pair<size_t, size_t> CutRawDepth(cv::Mat* raw_depth, double min_raw, double max_raw) {
  size_t below = 0, beyond = 0;
  if (raw_depth->empty() || raw_depth->type() != CV_16UC1) return {0, 0};
  for (int y = 0; y < raw_depth->rows; ++y) {
    uint16_t* row = raw_depth->ptr<uint16_t>(y);
    for (int x = 0; x < raw_depth->cols; ++x) {
      const uint16_t value = row[x];
      if (value == 0) continue;
      if (value > max_raw) {
        row[x] = 0;
        ++beyond;
      } else if (value < min_raw) {
        row[x] = 0;
        ++below;
      }
    }
  }
  return {below, beyond};
}

DepthCutSource::DepthCutSource(FrameSource& inner, double depth_min, double depth_max)
    : inner_(inner),
      min_raw_(depth_min * inner.calibration().depth_units_per_metre),
      max_raw_(depth_max * inner.calibration().depth_units_per_metre) {}

bool DepthCutSource::affine_applied() const { return AppliesDepthToColorAffine(calibration()); }

absl::StatusOr<RgbdFrame> DepthCutSource::LoadUncut(size_t index) {
  ASSIGN_OR_RETURN(RgbdFrame frame, inner_.LoadFrame(index));
  if (affine_applied()) frame.depth = ApplyDepthToColorAffine(frame.depth, calibration().depth_to_color_affine);
  return frame;
}

absl::StatusOr<RgbdFrame> DepthCutSource::LoadFrame(size_t index) {
  ASSIGN_OR_RETURN(RgbdFrame frame, inner_.LoadFrame(index));
  // A frame's depth may be shared with the inner source's cache: cut a copy (the affine's
  // resampling makes one).
  if (affine_applied()) {
    frame.depth = ApplyDepthToColorAffine(frame.depth, calibration().depth_to_color_affine);
  } else if (!frame.depth.empty()) {
    frame.depth = frame.depth.clone();
  }
  const auto [below, beyond] = CutRawDepth(&frame.depth, min_raw_, max_raw_);
  std::lock_guard<std::mutex> lock(mutex_);
  if (counted_.size() <= index) counted_.resize(index + 1, false);
  if (!counted_[index]) {
    counted_[index] = true;
    below_ += below;
    beyond_ += beyond;
    if (beyond > 0) ++frames_beyond_;
  }
  return frame;
}

}  // namespace rgbd

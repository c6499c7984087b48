// The job's depth range applied once, where the frames enter the pipeline (issue 23, "depth_max
// reaches every consumer of depth").
//
// Every stage reads depth: the odometry and the fusion, and on the RGB side Algorithm 1's depth
// test, the loop edges, the refinement's range residuals and the dense stage's priors, each with a
// range of its own (8 m, 4 m, ...). A range-extension experiment (`--depth-max 1.5`) is only honest
// when none of them sees the depth beyond the cut, so RunPipeline wraps its source in a
// DepthCutSource and every stage loads its frames from the wrapper: raw depth outside
// [depth_min, depth_max] is 0 (no measurement) in every frame any stage gets. The withheld depth
// stays available to the evaluation alone (LoadUncut, worker/evaluation/range_evaluation.h).
#pragma once

#include <atomic>
#include <mutex>
#include <vector>

#include "worker/pipeline/pipeline.h"

namespace rgbd {

class DepthCutSource : public FrameSource {
 public:
  // depth_min < depth_max, metres; the raw units come from the inner source's calibration.
  DepthCutSource(FrameSource& inner, double depth_min, double depth_max);

  // The inner source's calibration, or the job's own once OverrideCalibration was called (a colour
  // camera estimated from the scan, color_camera_check.h). Call it before any stage reads frames.
  const RgbdCalibration& calibration() const override { return overridden_ ? calibration_ : inner_.calibration(); }
  void OverrideCalibration(const RgbdCalibration& calibration) {
    calibration_ = calibration;
    overridden_ = true;
  }
  size_t size() const override { return inner_.size(); }
  absl::StatusOr<bool> WaitForFrame(size_t index) override { return inner_.WaitForFrame(index); }
  bool live() const override { return inner_.live(); }
  // The inner frame with depth outside the range set to 0, and, for depth that the sensor
  // registers to colour, moved by the calibration's §3.3.1 affine correction when it has one
  // (ApplyDepthToColorAffine): every stage reads depth through here, so every stage sees it
  // corrected. Thread-safe as the inner source is.
  absl::StatusOr<RgbdFrame> LoadFrame(size_t index) override;

  // The frame with the withheld depth included (corrected the same way): for the evaluation only.
  absl::StatusOr<RgbdFrame> LoadUncut(size_t index);

  // Whether LoadFrame applies the affine correction (report.json calibration.affine_applied).
  bool affine_applied() const;

  // Over the distinct frames loaded so far: the depth pixels removed beyond depth_max (the
  // reference an evaluation of the range extension has) and below depth_min.
  size_t pixels_cut_beyond() const { return beyond_.load(); }
  size_t pixels_cut_below() const { return below_.load(); }
  size_t frames_with_depth_beyond() const { return frames_beyond_.load(); }

 private:
  FrameSource& inner_;
  RgbdCalibration calibration_;
  bool overridden_ = false;
  double min_raw_;  // raw depth below this is cut
  double max_raw_;  // raw depth above this is cut
  std::mutex mutex_;
  std::vector<bool> counted_;  // frames whose cut pixels are in the counters (guarded by mutex_)
  std::atomic<size_t> beyond_{0}, below_{0}, frames_beyond_{0};
};

// Sets raw depth outside [min_raw, max_raw] to 0 in place; returns the pixels cut (below, beyond).
std::pair<size_t, size_t> CutRawDepth(cv::Mat* raw_depth, double min_raw, double max_raw);

}  // namespace rgbd

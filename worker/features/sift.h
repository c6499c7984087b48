// SIFT key points and descriptors of one colour image (Tang et al. 2016, §3.3.1: "thousands of SIFT
// key points ... in each RGB image ... with 640x480 pixels"; the paper used SiftGPU, this is
// OpenCV 4.6's cv::SIFT on the CPU).
//
// Key points are detected on the grey raw image and their positions are then undistorted with the
// colour camera's calibration (eq. 1-2, common/geometry/camera.h). This is equivalent to detecting on
// an undistorted image up to the small local stretch of the distortion (< 1 % scale change on the
// Kinect's lens), and it keeps both positions: the raw one to look up the registered depth (the
// depth image is registered to the raw colour image), the undistorted one for every geometric test.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>
#include <opencv2/flann.hpp>

#include "absl/status/statusor.h"
#include "common/geometry/camera.h"

namespace rgbd {

struct SiftOptions {
  int max_features = 4000;           // keep the strongest N key points (0 = all)
  int octave_layers = 3;             // DoG layers per octave (Lowe: 3)
  double contrast_threshold = 0.01;  // DoG contrast threshold; lower than OpenCV's 0.04 so that
                                     // 640x480 Kinect images give a few thousand key points
  double edge_threshold = 10.0;      // principal-curvature ratio bound (Lowe: 10)
  double sigma = 1.6;                // Gaussian blur of the first octave (Lowe: 1.6)
  // The finest octave: -1 doubles the image first (Lowe 2004 §3.3, OpenCV's and COLMAP's default),
  // 0 starts at the image's own resolution. OpenCV 4.6 always doubles its input, so 0 hands it the
  // image halved (INTER_AREA) and maps the key points back. The doubled octave has four times the
  // pixels of the next one, about three quarters of the pyramid (on fr1/rpy 0 took SIFT from 14.2
  // to 6.2 s), and its key points are the smallest, least repeatable ones (docs/rgb_side.md, "SIFT's first octave").
  int first_octave = -1;

  bool Check(std::string* why) const;
};

// The features of one frame. Index k addresses the same key point in every vector / row.
struct FrameFeatures {
  std::vector<Eigen::Vector2d> raw_pixels;          // position in the raw (distorted) image, pixels
  std::vector<Eigen::Vector2d> undistorted_pixels;  // position in the ideal pinhole image of
                                                    // camera.WithoutDistortion(), pixels
  cv::Mat descriptors;                              // size() x 128, CV_32F (FLANN k-d trees need floats)
  // FLANN k-d tree index over `descriptors`, built once by BuildMatchIndex (matching.h) so a frame
  // matched against several others is indexed once; null until then.
  std::shared_ptr<cv::flann::Index> index;

  int size() const { return static_cast<int>(raw_pixels.size()); }
  // Drops the descriptors (keeps the positions), to hold many frames in little memory.
  void ReleaseDescriptors() {
    index.reset();
    descriptors.release();
  }
};

// Detects and describes SIFT features in `color` (CV_8UC3 BGR or CV_8UC1 grey) seen by `camera`.
// Fails on an empty image or one whose size differs from the camera's.
absl::StatusOr<FrameFeatures> ExtractSiftFeatures(const cv::Mat& color, const PinholeCamera& camera,
                                                  const SiftOptions& options = {});

}  // namespace rgbd

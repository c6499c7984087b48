#include "worker/features/sift.h"

#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"

namespace rgbd {

bool SiftOptions::Check(std::string* why) const {
  if (max_features < 0) return *why = "sift.max_features must be >= 0", false;
  if (octave_layers < 1) return *why = "sift.octave_layers must be >= 1", false;
  if (!(contrast_threshold > 0)) return *why = "sift.contrast_threshold must be > 0", false;
  if (!(edge_threshold > 1)) return *why = "sift.edge_threshold must be > 1", false;
  if (!(sigma > 0)) return *why = "sift.sigma must be > 0", false;
  if (first_octave != -1 && first_octave != 0) return *why = "sift.first_octave must be -1 or 0", false;
  return true;
}

absl::StatusOr<FrameFeatures> ExtractSiftFeatures(const cv::Mat& color, const PinholeCamera& camera,
                                                  const SiftOptions& options) {
  std::string why;
  if (!options.Check(&why)) return absl::InvalidArgumentError(why);
  if (color.empty()) return absl::InvalidArgumentError("SIFT: empty image");
  if (color.cols != camera.width || color.rows != camera.height) {
    return absl::InvalidArgumentError(absl::StrCat("SIFT: image is ", color.cols, "x", color.rows,
                                                   ", the camera is ", camera.width, "x", camera.height));
  }
  cv::Mat grey;
  if (color.channels() == 3) {
    cv::cvtColor(color, grey, cv::COLOR_BGR2GRAY);
  } else if (color.channels() == 1) {
    grey = color;
  } else {
    return absl::InvalidArgumentError("SIFT: expected 1 or 3 channels");
  }
  if (grey.depth() != CV_8U) return absl::InvalidArgumentError("SIFT: expected an 8-bit image");

  cv::Ptr<cv::SIFT> sift = cv::SIFT::create(options.max_features, options.octave_layers,
                                            options.contrast_threshold, options.edge_threshold,
                                            options.sigma);
  std::vector<cv::KeyPoint> keypoints;
  FrameFeatures features;
  // OpenCV doubles its input with an INTER_LINEAR resize (doubled pixel u samples the input at
  // u / 2 - 1/4) and halves the key points' coordinates, so what it reports is a quarter pixel right
  // of and below the pixel-centred position (SiftTest.KeyPointsLieWhereTheBlobsAre measures it).
  // first_octave 0 hands it the image halved (INTER_AREA): half-image pixel j covers full pixels 2j
  // and 2j + 1, centre 2j + 1/2, so a reported p is at 2 (p - 1/4) + 1/2 = 2p.
  const bool halve = options.first_octave == 0 && grey.cols >= 2 && grey.rows >= 2;
  cv::Mat input = grey;
  if (halve) cv::resize(grey, input, cv::Size(grey.cols / 2, grey.rows / 2), 0, 0, cv::INTER_AREA);
  sift->detectAndCompute(input, cv::noArray(), keypoints, features.descriptors);
  const float scale = halve ? 2.0f : 1.0f;
  const cv::Point2f shift = halve ? cv::Point2f(0.0f, 0.0f) : cv::Point2f(-0.25f, -0.25f);
  for (cv::KeyPoint& keypoint : keypoints) {
    keypoint.pt = keypoint.pt * scale + shift;
    keypoint.size *= scale;
  }
  if (features.descriptors.empty()) features.descriptors = cv::Mat(0, 128, CV_32F);
  features.raw_pixels.reserve(keypoints.size());
  features.undistorted_pixels.reserve(keypoints.size());
  const PinholeCamera ideal = camera.WithoutDistortion();
  for (const cv::KeyPoint& keypoint : keypoints) {
    const Eigen::Vector2d raw(keypoint.pt.x, keypoint.pt.y);
    features.raw_pixels.push_back(raw);
    // Undistort through the normalised plane: pixel -> distorted normalised -> ideal pixel.
    const Eigen::Vector3d ray = camera.Unproject(raw, 1.0);
    features.undistorted_pixels.push_back(ideal.Project(ray));
  }
  return features;
}

}  // namespace rgbd

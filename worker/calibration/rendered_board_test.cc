// End to end on rendered images: checkerboard images drawn with a known camera (intrinsics and
// distortion), then corner detection and calibration must give that camera back.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>

#include <Eigen/Geometry>
#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include "worker/calibration/camera_calibration.h"
#include "worker/calibration/checkerboard.h"

namespace rgbd::calibration {
namespace {

constexpr int kSupersampling = 4;  // per pixel axis

// Rays (x, y, 1) of every sub-pixel sample, undistorted once for the camera.
std::vector<Eigen::Vector2d> SampleRays(const PinholeCamera& camera) {
  std::vector<Eigen::Vector2d> rays;
  rays.reserve(static_cast<size_t>(camera.width) * camera.height * kSupersampling * kSupersampling);
  for (int v = 0; v < camera.height; ++v) {
    for (int u = 0; u < camera.width; ++u) {
      for (int sv = 0; sv < kSupersampling; ++sv) {
        for (int su = 0; su < kSupersampling; ++su) {
          // Pixel centres are at integer coordinates (OpenCV's convention).
          const double pu = u - 0.5 + (su + 0.5) / kSupersampling;
          const double pv = v - 0.5 + (sv + 0.5) / kSupersampling;
          rays.push_back(camera.Undistort({(pu - camera.cx) / camera.fx, (pv - camera.cy) / camera.fy}));
        }
      }
    }
  }
  return rays;
}

// Grey image of the board: squares of `square_size`, inner corners at (c, r) * square_size, a white
// margin of one square around the squares, mid-grey beyond.
cv::Mat RenderBoard(const PinholeCamera& camera, const std::vector<Eigen::Vector2d>& rays, const BoardGeometry& board,
                    const Rigid3d& camera_from_board) {
  const Eigen::Matrix3d rotation = camera_from_board.linear();
  const Eigen::Vector3d normal = rotation.col(2);
  const Eigen::Vector3d origin = camera_from_board.translation();
  const double s = board.square_size;
  cv::Mat image(camera.height, camera.width, CV_8UC1);
  size_t k = 0;
  for (int v = 0; v < camera.height; ++v) {
    for (int u = 0; u < camera.width; ++u) {
      double sum = 0.0;
      for (int sample = 0; sample < kSupersampling * kSupersampling; ++sample, ++k) {
        const Eigen::Vector3d ray(rays[k].x(), rays[k].y(), 1.0);
        const double along = normal.dot(origin) / normal.dot(ray);
        const Eigen::Vector3d point_in_board = rotation.transpose() * (along * ray - origin);
        const double cx = std::floor(point_in_board.x() / s), cy = std::floor(point_in_board.y() / s);
        double value = 128.0;
        if (cx >= -2 && cx <= board.cols && cy >= -2 && cy <= board.rows) {
          value = 235.0;  // margin
          if (cx >= -1 && cx < board.cols && cy >= -1 && cy < board.rows) {
            value = (static_cast<int>(cx + cy) & 1) ? 235.0 : 20.0;
          }
        }
        sum += value;
      }
      image.at<uint8_t>(v, u) = cv::saturate_cast<uint8_t>(sum / (kSupersampling * kSupersampling));
    }
  }
  return image;
}

TEST(RenderedBoard, DetectionAndCalibrationRecoverTheCamera) {
  PinholeCamera truth;
  truth.width = 640;
  truth.height = 480;
  truth.fx = 545.0;
  truth.fy = 541.0;
  truth.cx = 318.0;
  truth.cy = 244.0;
  truth.distortion = {-0.18, 0.06, 0.001, -0.0015, 0.0};
  BoardGeometry board;
  board.cols = 9;
  board.rows = 6;
  board.square_size = 0.03;
  const std::vector<Eigen::Vector2d> rays = SampleRays(truth);

  std::mt19937 rng(42);
  std::uniform_real_distribution<double> tilt(-0.55, 0.55), spin(-0.25, 0.25), depth(0.4, 0.6), lateral(-0.08, 0.08);
  std::normal_distribution<double> grey_noise(0.0, 2.0);
  const Eigen::Vector3d centre(0.5 * (board.cols - 1) * board.square_size, 0.5 * (board.rows - 1) * board.square_size,
                               0);
  std::vector<std::vector<Eigen::Vector2d>> views;
  int rendered = 0;
  while (views.size() < 14 && rendered < 40) {
    Rigid3d camera_from_board = Rigid3d::Identity();
    camera_from_board.linear() = (Eigen::AngleAxisd(tilt(rng), Eigen::Vector3d::UnitX()) *
                                  Eigen::AngleAxisd(tilt(rng), Eigen::Vector3d::UnitY()) *
                                  Eigen::AngleAxisd(spin(rng), Eigen::Vector3d::UnitZ()))
                                     .toRotationMatrix();
    const double z = depth(rng);
    camera_from_board.translation() =
        Eigen::Vector3d(lateral(rng), 0.7 * lateral(rng), z) - camera_from_board.linear() * centre;
    cv::Mat image = RenderBoard(truth, rays, board, camera_from_board);
    for (auto it = image.begin<uint8_t>(); it != image.end<uint8_t>(); ++it) {
      *it = cv::saturate_cast<uint8_t>(*it + grey_noise(rng));
    }
    ++rendered;
    auto corners = DetectCheckerboardCorners(image, board);
    if (!corners.ok()) continue;
    // The detector's corner 0 must be the board's corner 0 (a 180-degree flip is possible for
    // symmetric-looking boards); compare with the true projection.
    const Eigen::Vector2d expected_first = truth.Project(camera_from_board * Eigen::Vector3d::Zero());
    if (((*corners)[0] - expected_first).norm() > 5.0) std::reverse(corners->begin(), corners->end());
    ASSERT_LT(((*corners)[0] - expected_first).norm(), 2.0);
    views.push_back(std::move(*corners));
  }
  ASSERT_GE(views.size(), 10u) << "board found in only " << views.size() << " of " << rendered << " renderings";

  const auto result = CalibrateCamera(board, views, truth.width, truth.height);
  ASSERT_TRUE(result.ok()) << result.status();
  std::printf("rendered (%d views):\n%s", static_cast<int>(views.size()), result->BriefReport().c_str());
  // Rendering and sub-pixel refinement leave a small systematic corner error, so the tolerances are
  // absolute here rather than multiples of the (tiny) standard deviations.
  EXPECT_LT(result->rms_px, 0.15);
  EXPECT_NEAR(result->camera.fx, truth.fx, 0.003 * truth.fx);
  EXPECT_NEAR(result->camera.fy, truth.fy, 0.003 * truth.fy);
  EXPECT_NEAR(result->camera.cx, truth.cx, 1.0);
  EXPECT_NEAR(result->camera.cy, truth.cy, 1.0);
  EXPECT_NEAR(result->camera.distortion[0], truth.distortion[0], 0.01);
  EXPECT_NEAR(result->camera.distortion[2], truth.distortion[2], 5e-4);
  EXPECT_NEAR(result->camera.distortion[3], truth.distortion[3], 5e-4);
  // And, as the issue asks, every parameter within 3 reported standard deviations of the truth
  // (the corner noise here is about 0.05 px, so this also bounds the rendering bias).
  const double truth_values[kNumCameraParameters] = {truth.fx, truth.fy, truth.cx, truth.cy, truth.distortion[0],
                                                     truth.distortion[1], truth.distortion[2], truth.distortion[3],
                                                     truth.distortion[4]};
  const PinholeCamera& c = result->camera;
  const double estimated[kNumCameraParameters] = {c.fx, c.fy, c.cx, c.cy, c.distortion[0], c.distortion[1],
                                                  c.distortion[2], c.distortion[3], c.distortion[4]};
  for (int i = 0; i < kNumCameraParameters; ++i) {
    EXPECT_LT(std::abs(estimated[i] - truth_values[i]), 3.0 * result->std_dev[i]) << CameraParameterName(i);
  }
}

}  // namespace
}  // namespace rgbd::calibration

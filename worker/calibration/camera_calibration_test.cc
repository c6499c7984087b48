#include "worker/calibration/camera_calibration.h"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <string>

#include <Eigen/Geometry>
#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>
#include <opencv2/imgcodecs.hpp>

namespace rgbd::calibration {
namespace {

// ---------------------------------------------------------------------------------------------
// Synthetic corners: a known board seen by a known camera from random poses, plus pixel noise.

PinholeCamera TrueCamera() {
  PinholeCamera camera;
  camera.width = 640;
  camera.height = 480;
  camera.fx = 532.0;
  camera.fy = 528.5;
  camera.cx = 324.0;
  camera.cy = 238.0;
  camera.distortion = {-0.22, 0.09, 0.0015, -0.0008, -0.03};
  return camera;
}

BoardGeometry Board() {
  BoardGeometry board;
  board.cols = 9;
  board.rows = 6;
  board.square_size = 0.025;
  return board;
}

// A board pose facing the camera, tilted by up to `max_tilt` radians, with its centre at a random
// place in the field of view.
Rigid3d RandomCameraFromBoard(const BoardGeometry& board, std::mt19937& rng) {
  std::uniform_real_distribution<double> tilt(-0.6, 0.6), spin(-0.3, 0.3), depth(0.3, 0.55), lateral(-0.09, 0.09);
  const Eigen::Vector3d centre(0.5 * (board.cols - 1) * board.square_size, 0.5 * (board.rows - 1) * board.square_size, 0);
  Rigid3d pose = Rigid3d::Identity();
  pose.linear() = (Eigen::AngleAxisd(tilt(rng), Eigen::Vector3d::UnitX()) *
                   Eigen::AngleAxisd(tilt(rng), Eigen::Vector3d::UnitY()) *
                   Eigen::AngleAxisd(spin(rng), Eigen::Vector3d::UnitZ()))
                      .toRotationMatrix();
  const double z = depth(rng);
  const Eigen::Vector3d centre_in_camera(lateral(rng) * z / 0.4, 0.75 * lateral(rng) * z / 0.4, z);
  pose.translation() = centre_in_camera - pose.linear() * centre;
  return pose;
}

// Corners of `camera_from_board` with noise; empty when a corner falls outside the image.
std::vector<Eigen::Vector2d> ProjectBoard(const PinholeCamera& camera, const BoardGeometry& board,
                                          const Rigid3d& camera_from_board, double noise_px, std::mt19937& rng) {
  std::normal_distribution<double> noise(0.0, noise_px);
  std::vector<Eigen::Vector2d> pixels;
  for (const Eigen::Vector3d& corner : board.CornersInBoard()) {
    const Eigen::Vector2d pixel = camera.Project(camera_from_board * corner);
    if (pixel.x() < 0 || pixel.y() < 0 || pixel.x() > camera.width - 1 || pixel.y() > camera.height - 1) return {};
    pixels.push_back(pixel + Eigen::Vector2d(noise(rng), noise(rng)));
  }
  return pixels;
}

std::array<double, kNumCameraParameters> Parameters(const PinholeCamera& c) {
  return {c.fx, c.fy, c.cx, c.cy, c.distortion[0], c.distortion[1], c.distortion[2], c.distortion[3], c.distortion[4]};
}

std::vector<std::vector<Eigen::Vector2d>> SyntheticViews(const PinholeCamera& camera, int count, double noise_px,
                                                         std::mt19937& rng, std::vector<Rigid3d>* poses = nullptr) {
  std::vector<std::vector<Eigen::Vector2d>> views;
  while (static_cast<int>(views.size()) < count) {
    const Rigid3d pose = RandomCameraFromBoard(Board(), rng);
    auto pixels = ProjectBoard(camera, Board(), pose, noise_px, rng);
    if (pixels.empty()) continue;
    views.push_back(std::move(pixels));
    if (poses) poses->push_back(pose);
  }
  return views;
}

TEST(CalibrateCamera, NoiseFreeCornersGiveTheTrueCamera) {
  std::mt19937 rng(11);
  const PinholeCamera truth = TrueCamera();
  const auto views = SyntheticViews(truth, 12, 0.0, rng);
  const auto result = CalibrateCamera(Board(), views, truth.width, truth.height);
  ASSERT_TRUE(result.ok()) << result.status();
  const auto estimate = Parameters(result->camera);
  const auto expected = Parameters(truth);
  for (int i = 0; i < kNumCameraParameters; ++i) {
    EXPECT_NEAR(estimate[i], expected[i], 1e-6 * std::max(1.0, std::abs(expected[i]))) << CameraParameterName(i);
  }
  EXPECT_LT(result->rms_px, 1e-6);
  // The closed form (no distortion) is only a starting point, but it must be in the right place.
  EXPECT_NEAR(result->initial.fx, truth.fx, 0.1 * truth.fx);
}

TEST(CalibrateCamera, RecoversParametersWithinReportedStandardDeviations) {
  std::mt19937 rng(2016);
  const PinholeCamera truth = TrueCamera();
  const double noise_px = 0.2;
  const auto views = SyntheticViews(truth, 30, noise_px, rng);
  const auto result = CalibrateCamera(Board(), views, truth.width, truth.height);
  ASSERT_TRUE(result.ok()) << result.status();
  ASSERT_TRUE(result->covariance_ok);
  std::printf("%s", result->BriefReport().c_str());
  // The estimated corner noise matches the simulated one.
  EXPECT_NEAR(result->sigma_px, noise_px, 0.1 * noise_px);
  const auto estimate = Parameters(result->camera);
  const auto expected = Parameters(truth);
  for (int i = 0; i < kNumCameraParameters; ++i) {
    const double std_dev = result->std_dev[i];
    ASSERT_TRUE(std::isfinite(std_dev) && std_dev > 0) << CameraParameterName(i);
    EXPECT_LT(std::abs(estimate[i] - expected[i]), 3.0 * std_dev)
        << CameraParameterName(i) << " estimate " << estimate[i] << " true " << expected[i] << " std " << std_dev;
  }
}

// The reported standard deviations are neither inflated nor too small: over repeated noisy
// calibrations of the same views, the spread of the estimates matches them.
TEST(CalibrateCamera, StandardDeviationsMatchMonteCarloSpread) {
  std::mt19937 rng(5);
  const PinholeCamera truth = TrueCamera();
  std::vector<Rigid3d> poses;
  SyntheticViews(truth, 15, 0.0, rng, &poses);
  const int trials = 40;
  std::array<double, kNumCameraParameters> sum_squared{};
  std::array<double, kNumCameraParameters> predicted{};
  CalibrationOptions options;
  for (int trial = 0; trial < trials; ++trial) {
    std::vector<std::vector<Eigen::Vector2d>> views;
    for (const Rigid3d& pose : poses) views.push_back(ProjectBoard(truth, Board(), pose, 0.25, rng));
    options.compute_covariance = trial == 0;
    const auto result = CalibrateCamera(Board(), views, truth.width, truth.height, options);
    ASSERT_TRUE(result.ok()) << result.status();
    if (trial == 0) predicted = result->std_dev;
    const auto estimate = Parameters(result->camera);
    const auto expected = Parameters(truth);
    for (int i = 0; i < kNumCameraParameters; ++i) sum_squared[i] += std::pow(estimate[i] - expected[i], 2);
  }
  for (int i = 0; i < kNumCameraParameters; ++i) {
    const double empirical = std::sqrt(sum_squared[i] / trials);
    std::printf("  %s: predicted std %.6g, Monte Carlo RMS error %.6g (ratio %.2f)\n", CameraParameterName(i),
                predicted[i], empirical, empirical / predicted[i]);
    // 40 trials estimate a standard deviation to about +-11 % (one sigma); allow a wide band.
    EXPECT_GT(empirical, 0.6 * predicted[i]) << CameraParameterName(i);
    EXPECT_LT(empirical, 1.5 * predicted[i]) << CameraParameterName(i);
  }
}

TEST(CalibrateCamera, HoldsDisabledCoefficientsAtZero) {
  std::mt19937 rng(3);
  PinholeCamera truth = TrueCamera();
  truth.distortion = {-0.2, 0.05, 0, 0, 0};
  const auto views = SyntheticViews(truth, 10, 0.1, rng);
  CalibrationOptions options;
  options.estimate_k3 = false;
  options.estimate_tangential = false;
  const auto result = CalibrateCamera(Board(), views, truth.width, truth.height, options);
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->camera.distortion[2], 0.0);
  EXPECT_EQ(result->camera.distortion[3], 0.0);
  EXPECT_EQ(result->camera.distortion[4], 0.0);
  EXPECT_EQ(result->std_dev[kK3], 0.0);
  EXPECT_NEAR(result->camera.distortion[0], -0.2, 0.01);
}

TEST(CalibrateCamera, RejectsTooFewViewsAndBadCorners) {
  std::mt19937 rng(1);
  const PinholeCamera truth = TrueCamera();
  auto views = SyntheticViews(truth, 2, 0.1, rng);
  views.push_back({});  // board not found in this one
  EXPECT_TRUE(absl::IsFailedPrecondition(CalibrateCamera(Board(), views, 640, 480).status()));
  views.back() = {Eigen::Vector2d(1, 2)};
  EXPECT_TRUE(absl::IsInvalidArgument(CalibrateCamera(Board(), views, 640, 480).status()));
}

// A rig: the first camera sits 7.5 cm to the left of the second, slightly rotated.
Rigid3d TrueFirstFromSecond() {
  Rigid3d pose = Rigid3d::Identity();
  pose.linear() = Eigen::AngleAxisd(0.02, Eigen::Vector3d(0.2, 1.0, -0.1).normalized()).toRotationMatrix();
  pose.translation() = Eigen::Vector3d(-0.075, 0.002, 0.001);
  return pose;
}

TEST(CalibrateStereo, RecoversRigWithinReportedStandardDeviations) {
  std::mt19937 rng(77);
  const PinholeCamera first_truth = TrueCamera();
  PinholeCamera second_truth = TrueCamera();
  second_truth.fx = 580.0;
  second_truth.fy = 581.0;
  second_truth.cx = 331.6;
  second_truth.cy = 236.6;
  second_truth.distortion = {-0.1, 0.3, -0.002, 0.001, -0.5};
  const Rigid3d first_from_second = TrueFirstFromSecond();
  std::vector<std::vector<Eigen::Vector2d>> first_views, second_views;
  while (first_views.size() < 20) {
    const Rigid3d second_from_board = RandomCameraFromBoard(Board(), rng);
    auto second = ProjectBoard(second_truth, Board(), second_from_board, 0.2, rng);
    auto first = ProjectBoard(first_truth, Board(), first_from_second * second_from_board, 0.2, rng);
    if (first.empty() && second.empty()) continue;
    first_views.push_back(std::move(first));
    second_views.push_back(std::move(second));
  }
  const auto result = CalibrateStereo(Board(), first_views, 640, 480, second_views, 640, 480);
  ASSERT_TRUE(result.ok()) << result.status();
  ASSERT_TRUE(result->covariance_ok);
  std::printf("%s", result->BriefReport().c_str());
  EXPECT_NEAR(result->sigma_px, 0.2, 0.02);
  const auto check_camera = [](const CameraCalibrationResult& r, const PinholeCamera& truth) {
    const auto estimate = Parameters(r.camera);
    const auto expected = Parameters(truth);
    for (int i = 0; i < kNumCameraParameters; ++i) {
      EXPECT_LT(std::abs(estimate[i] - expected[i]), 3.0 * r.std_dev[i]) << CameraParameterName(i);
    }
  };
  check_camera(result->first, first_truth);
  check_camera(result->second, second_truth);
  // Relative pose: angle-axis difference and translation, each within 3 sigma.
  const Eigen::AngleAxisd estimated_rotation(result->first_from_second.linear());
  const Eigen::AngleAxisd true_rotation(first_from_second.linear());
  const Eigen::Vector3d rotation_error =
      estimated_rotation.angle() * estimated_rotation.axis() - true_rotation.angle() * true_rotation.axis();
  const Eigen::Vector3d translation_error = result->first_from_second.translation() - first_from_second.translation();
  for (int i = 0; i < 3; ++i) {
    EXPECT_LT(std::abs(rotation_error[i]), 3.0 * result->relative_pose_std_dev[i]) << "r" << i;
    EXPECT_LT(std::abs(translation_error[i]), 3.0 * result->relative_pose_std_dev[3 + i]) << "t" << i;
  }
}

// ---------------------------------------------------------------------------------------------
// OpenCV's sample stereo chessboards (../shared/data), against OpenCV's reference and
// cv::calibrateCamera / cv::stereoCalibrate on the same corners.

std::string DataDir() {
  const char* source = std::getenv("RGBD_SOURCE_DIR");
  return std::string(source ? source : ".") + "/../shared/data/calibration/opencv_stereo_chessboard_9x6/";
}

struct DetectedSet {
  std::vector<std::vector<Eigen::Vector2d>> views;  // empty where the board was not found
  int width = 0;
  int height = 0;
};

DetectedSet Detect(const std::string& side) {
  DetectedSet set;
  for (int i = 1; i <= 14; ++i) {
    if (i == 10) continue;
    char name[32];
    std::snprintf(name, sizeof(name), "%s%02d.jpg", side.c_str(), i);
    const cv::Mat image = cv::imread(DataDir() + name, cv::IMREAD_GRAYSCALE);
    if (image.empty()) continue;
    set.width = image.cols;
    set.height = image.rows;
    auto corners = DetectCheckerboardCorners(image, Board());
    set.views.push_back(corners.ok() ? std::move(*corners) : std::vector<Eigen::Vector2d>{});
  }
  return set;
}

std::vector<cv::Point2f> ToCv(const std::vector<Eigen::Vector2d>& pixels) {
  std::vector<cv::Point2f> points;
  for (const auto& p : pixels) points.emplace_back(static_cast<float>(p.x()), static_cast<float>(p.y()));
  return points;
}

std::vector<cv::Point3f> BoardCv() {
  std::vector<cv::Point3f> points;
  for (const auto& p : Board().CornersInBoard()) points.emplace_back(p.x(), p.y(), p.z());
  return points;
}

struct OpenCvReference {
  double fx = 0, fy = 0, cx = 0, cy = 0;
};

OpenCvReference ReadReferenceYaml() {
  cv::FileStorage fs(DataDir() + "left_intrinsics.yml", cv::FileStorage::READ);
  cv::Mat k;
  fs["camera_matrix"] >> k;
  OpenCvReference reference;
  if (k.empty()) return reference;
  reference.fx = k.at<double>(0, 0);
  reference.fy = k.at<double>(1, 1);
  reference.cx = k.at<double>(0, 2);
  reference.cy = k.at<double>(1, 2);
  return reference;
}

TEST(CalibrateCameraOnOpenCvSample, AgreesWithReferenceAndCalibrateCamera) {
  const DetectedSet left = Detect("left");
  ASSERT_GE(left.views.size(), 13u) << "missing data in " << DataDir();
  const auto result = CalibrateCamera(Board(), left.views, left.width, left.height);
  ASSERT_TRUE(result.ok()) << result.status();
  ASSERT_TRUE(result->covariance_ok);
  std::printf("ours (left):\n%s", result->BriefReport().c_str());

  // OpenCV's reference calibration of the same images (left_intrinsics.yml).
  const OpenCvReference reference = ReadReferenceYaml();
  ASSERT_GT(reference.fx, 0);
  EXPECT_NEAR(result->camera.fx, reference.fx, 0.01 * reference.fx);
  EXPECT_NEAR(result->camera.fy, reference.fy, 0.01 * reference.fy);
  EXPECT_NEAR(result->camera.cx, reference.cx, 5.0);
  EXPECT_NEAR(result->camera.cy, reference.cy, 5.0);

  // cv::calibrateCamera on exactly the same corners, same model (free fx, fy, 5 coefficients).
  std::vector<std::vector<cv::Point3f>> object_points;
  std::vector<std::vector<cv::Point2f>> image_points;
  for (const auto& view : left.views) {
    if (view.empty()) continue;
    object_points.push_back(BoardCv());
    image_points.push_back(ToCv(view));
  }
  cv::Mat k, dist;
  std::vector<cv::Mat> rvecs, tvecs;
  const double opencv_rms = cv::calibrateCamera(object_points, image_points, cv::Size(left.width, left.height), k, dist,
                                                rvecs, tvecs, 0,
                                                cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 200, 1e-12));
  std::printf("cv::calibrateCamera: rms %.4f fx %.3f fy %.3f cx %.3f cy %.3f dist %.5f %.5f %.5f %.5f %.5f\n", opencv_rms,
              k.at<double>(0, 0), k.at<double>(1, 1), k.at<double>(0, 2), k.at<double>(1, 2), dist.at<double>(0),
              dist.at<double>(1), dist.at<double>(2), dist.at<double>(3), dist.at<double>(4));
  EXPECT_NEAR(result->camera.fx, k.at<double>(0, 0), 0.005 * k.at<double>(0, 0));
  EXPECT_NEAR(result->camera.fy, k.at<double>(1, 1), 0.005 * k.at<double>(1, 1));
  EXPECT_NEAR(result->camera.cx, k.at<double>(0, 2), 2.0);
  EXPECT_NEAR(result->camera.cy, k.at<double>(1, 2), 2.0);
  EXPECT_NEAR(result->rms_px, opencv_rms, 0.05);
  // The paper reports every parameter with its standard deviation; these must be finite, positive.
  for (int i = 0; i < kNumCameraParameters; ++i) {
    EXPECT_TRUE(std::isfinite(result->std_dev[i]) && result->std_dev[i] > 0) << CameraParameterName(i);
  }
}

TEST(CalibrateStereoOnOpenCvSample, AgreesWithStereoCalibrate) {
  const DetectedSet left = Detect("left");
  const DetectedSet right = Detect("right");
  ASSERT_EQ(left.views.size(), right.views.size());
  ASSERT_GE(left.views.size(), 13u);
  // first = left, second = right: first_from_second = left_from_right.
  const auto result = CalibrateStereo(Board(), left.views, left.width, left.height, right.views, right.width, right.height);
  ASSERT_TRUE(result.ok()) << result.status();
  ASSERT_TRUE(result->covariance_ok);
  std::printf("ours (stereo):\n%s", result->BriefReport().c_str());

  std::vector<std::vector<cv::Point3f>> object_points;
  std::vector<std::vector<cv::Point2f>> left_points, right_points;
  for (size_t i = 0; i < left.views.size(); ++i) {
    if (left.views[i].empty() || right.views[i].empty()) continue;
    object_points.push_back(BoardCv());
    left_points.push_back(ToCv(left.views[i]));
    right_points.push_back(ToCv(right.views[i]));
  }
  ASSERT_EQ(static_cast<int>(object_points.size()), result->num_common_views);
  const cv::Size size(left.width, left.height);
  const cv::TermCriteria criteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 200, 1e-12);
  cv::Mat k_left, d_left, k_right, d_right;
  std::vector<cv::Mat> rvecs, tvecs;
  cv::calibrateCamera(object_points, left_points, size, k_left, d_left, rvecs, tvecs, 0, criteria);
  cv::calibrateCamera(object_points, right_points, size, k_right, d_right, rvecs, tvecs, 0, criteria);
  cv::Mat rotation, translation, essential, fundamental;
  const double opencv_rms = cv::stereoCalibrate(object_points, left_points, right_points, k_left, d_left, k_right, d_right,
                                                size, rotation, translation, essential, fundamental,
                                                cv::CALIB_USE_INTRINSIC_GUESS, criteria);
  // OpenCV's R, T map left-camera points to the right camera: right_from_left.
  Eigen::Matrix3d right_from_left_rotation;
  Eigen::Vector3d right_from_left_translation;
  cv::cv2eigen(rotation, right_from_left_rotation);
  cv::cv2eigen(translation, right_from_left_translation);
  Rigid3d right_from_left = Rigid3d::Identity();
  right_from_left.linear() = right_from_left_rotation;
  right_from_left.translation() = right_from_left_translation;
  const Rigid3d opencv_left_from_right = right_from_left.inverse();
  std::printf("cv::stereoCalibrate: rms %.4f left_from_right t = %.5f %.5f %.5f, angle %.4f deg; right fx %.3f\n",
              opencv_rms, opencv_left_from_right.translation().x(), opencv_left_from_right.translation().y(),
              opencv_left_from_right.translation().z(),
              Eigen::AngleAxisd(opencv_left_from_right.linear()).angle() * 180.0 / M_PI, k_right.at<double>(0, 0));

  EXPECT_NEAR(result->rms_px, opencv_rms, 0.05);
  EXPECT_NEAR(result->first.camera.fx, k_left.at<double>(0, 0), 0.005 * k_left.at<double>(0, 0));
  EXPECT_NEAR(result->second.camera.fx, k_right.at<double>(0, 0), 0.005 * k_right.at<double>(0, 0));
  EXPECT_NEAR(result->second.camera.cx, k_right.at<double>(0, 2), 2.0);
  EXPECT_NEAR(result->second.camera.cy, k_right.at<double>(1, 2), 2.0);
  // Baseline: same length within 1 %, direction within 1 degree; rotation within 0.2 degrees.
  const Eigen::Vector3d ours = result->first_from_second.translation();
  const Eigen::Vector3d theirs = opencv_left_from_right.translation();
  EXPECT_NEAR(ours.norm(), theirs.norm(), 0.01 * theirs.norm());
  EXPECT_LT(std::acos(std::min(1.0, ours.normalized().dot(theirs.normalized()))) * 180.0 / M_PI, 1.0);
  const double rotation_difference_deg =
      Eigen::AngleAxisd(result->first_from_second.linear() * opencv_left_from_right.linear().transpose()).angle() * 180.0 /
      M_PI;
  EXPECT_LT(rotation_difference_deg, 0.2);
  for (double s : result->relative_pose_std_dev) EXPECT_TRUE(std::isfinite(s) && s > 0);
}

}  // namespace
}  // namespace rgbd::calibration

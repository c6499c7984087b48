#include "worker/calibration/edge_alignment.h"

#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <opencv2/imgproc.hpp>
#include <random>

#include "common/dataset/dataset.h"

namespace rgbd {
namespace {

// Fronto-parallel discs (in the depth camera's frame) in front of a wall: every disc's rim is an
// occluding contour of the depth image and an edge of the colour image.
struct Disc {
  Eigen::Vector3d centre;  // depth-camera frame, metres
  double radius;
  uint8_t grey;
};
constexpr double kWallZ = 3.5;

// Nearest surface along the ray origin + s * direction (depth-camera frame): its depth-frame z and
// grey level.
std::pair<double, uint8_t> Trace(const std::vector<Disc>& discs, const Eigen::Vector3d& origin,
                                 const Eigen::Vector3d& direction) {
  double best_s = (kWallZ - origin.z()) / direction.z();
  uint8_t grey = 200;
  for (const Disc& disc : discs) {
    const double s = (disc.centre.z() - origin.z()) / direction.z();
    if (s <= 0.0 || s >= best_s) continue;
    const Eigen::Vector3d p = origin + s * direction;
    if ((p.head<2>() - disc.centre.head<2>()).norm() < disc.radius) {
      best_s = s;
      grey = disc.grey;
    }
  }
  return {origin.z() + best_s * direction.z(), grey};
}

struct Scene {
  RgbdCalibration truth;
  std::vector<std::pair<cv::Mat, cv::Mat>> frames;  // raw depth, colour
};

// fatten_px > 0 grows every foreground silhouette of the depth images by that many pixels (a min
// filter), as structured-light depth does.
Scene MakeScene(int fatten_px = 0) {
  Scene scene;
  RgbdCalibration& c = scene.truth;
  c.depth = {640, 480, 585.0, 585.0, 320.0, 240.0, {0, 0, 0, 0, 0}};
  c.color = {640, 480, 530.0, 530.0, 326.0, 236.0, {0, 0, 0, 0, 0}};
  c.color_from_depth.translation() = Eigen::Vector3d(-0.025, 0.0, 0.0);
  c.depth_units_per_metre = 1000.0;
  c.depth_registered_to_color = false;
  std::mt19937 random(7);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const Rigid3d depth_from_color = c.color_from_depth.inverse();
  for (int f = 0; f < 6; ++f) {
    std::vector<Disc> discs;
    for (int k = 0; k < 4; ++k) {
      const double z = 0.8 + 1.8 * unit(random);
      discs.push_back({Eigen::Vector3d((unit(random) - 0.5) * 0.9 * z, (unit(random) - 0.5) * 0.6 * z, z),
                       0.08 + 0.12 * unit(random) * z, static_cast<uint8_t>(20 + 60 * k)});
    }
    cv::Mat depth(480, 640, CV_16UC1), color(480, 640, CV_8UC1);
    for (int v = 0; v < 480; ++v) {
      for (int u = 0; u < 640; ++u) {
        const Eigen::Vector3d ray((u - c.depth.cx) / c.depth.fx, (v - c.depth.cy) / c.depth.fy, 1.0);
        depth.at<uint16_t>(v, u) =
            static_cast<uint16_t>(std::lround(Trace(discs, Eigen::Vector3d::Zero(), ray).first * 1000));
        const Eigen::Vector3d color_ray((u - c.color.cx) / c.color.fx, (v - c.color.cy) / c.color.fy, 1.0);
        color.at<uint8_t>(v, u) =
            Trace(discs, depth_from_color.translation(), depth_from_color.linear() * color_ray).second;
      }
    }
    cv::GaussianBlur(color, color, cv::Size(0, 0), 0.7);  // a lens, not a perfect step
    if (fatten_px > 0) {
      cv::erode(depth, depth, cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * fatten_px + 1, 2 * fatten_px + 1)));
    }
    cv::Mat bgr;
    cv::cvtColor(color, bgr, cv::COLOR_GRAY2BGR);
    scene.frames.emplace_back(depth, bgr);
  }
  return scene;
}

std::vector<EdgeFrame> Frames(const Scene& scene, const RgbdCalibration& calibration,
                              const EdgeAlignmentOptions& options) {
  std::vector<EdgeFrame> frames;
  for (const auto& [depth, color] : scene.frames) frames.push_back(MakeEdgeFrame(depth, color, calibration, options));
  return frames;
}

TEST(EdgeAlignmentTest, DepthEdgesAreTheNearSideOfDiscontinuities) {
  const Scene scene = MakeScene();
  const std::vector<DepthEdge> edges = FindDepthEdges(scene.frames[0].first, scene.truth, {});
  ASSERT_GT(edges.size(), 200u);
  for (const DepthEdge& edge : edges) {
    EXPECT_LT(edge.point.z(), kWallZ - 0.1);  // never the wall behind
    // One depth pixel at the edge's depth: z / f metres.
    EXPECT_NEAR(edge.outward.norm(), edge.point.z() / scene.truth.depth.fx, 1e-3 * edge.point.z());
  }
}

TEST(EdgeAlignmentTest, TheTrueRigScoresHigherThanTheIdentityExtrinsicAndTheDepthCamera) {
  const Scene scene = MakeScene();
  const EdgeAlignmentOptions options;
  const std::vector<EdgeFrame> frames = Frames(scene, scene.truth, options);
  long used = 0;
  const double truth = EdgeAlignmentScore(frames, scene.truth.color, scene.truth.color_from_depth, true, &used);
  EXPECT_GT(used, 1000);
  const double identity = EdgeAlignmentScore(frames, scene.truth.color, Rigid3d::Identity(), true);
  const double depth_camera = EdgeAlignmentScore(frames, scene.truth.depth, Rigid3d::Identity(), true);
  EXPECT_GT(truth, 1.3 * identity);
  EXPECT_GT(truth, 1.3 * depth_camera);
}

// Where a point lands in colour under the truth and under an estimate, near and far, over the image:
// principal point and translation trade against each other except through parallax.
double LargestDisplacementPx(const RgbdCalibration& truth, const PinholeCamera& color,
                             const Rigid3d& color_from_depth) {
  double largest = 0.0;
  for (const double z : {0.9, 1.5, 2.5}) {
    for (const Eigen::Vector2d& pixel :
         {Eigen::Vector2d(100, 80), Eigen::Vector2d(320, 240), Eigen::Vector2d(560, 420)}) {
      const Eigen::Vector3d point = truth.depth.Unproject(pixel, z);
      const Eigen::Vector2d expected = truth.color.Project(truth.color_from_depth * point);
      largest = std::max(largest, (expected - color.Project(color_from_depth * point)).norm());
    }
  }
  return largest;
}

TEST(EdgeAlignmentTest, LeavesTheTrueCameraWhereItIs) {
  const Scene scene = MakeScene();
  const EdgeAlignmentOptions options;
  const std::vector<EdgeFrame> frames = Frames(scene, scene.truth, options);
  const ColorCameraEstimate estimate = EstimateColorCamera(frames, scene.truth, options);
  EXPECT_LT(estimate.score, 1.05 * estimate.initial_score);
  EXPECT_LT(LargestDisplacementPx(scene.truth, estimate.color, estimate.color_from_depth), 0.5);
  EXPECT_LT(estimate.silhouette_inset_px, 0.5);
}

TEST(EdgeAlignmentTest, RecoversTheColourCameraFromTheDepthCameraGuess) {
  const Scene scene = MakeScene();
  // The guess a dataset like 7-Scenes gives: the depth camera for both, no offset.
  RgbdCalibration guess = scene.truth;
  guess.color = guess.depth;
  guess.color_from_depth = Rigid3d::Identity();
  const EdgeAlignmentOptions options;
  const std::vector<EdgeFrame> frames = Frames(scene, guess, options);
  const ColorCameraEstimate estimate = EstimateColorCamera(frames, guess, options);
  EXPECT_GT(estimate.score, 1.3 * estimate.initial_score);
  EXPECT_NEAR(estimate.color.fx, 530.0, 0.01 * 530.0);
  EXPECT_DOUBLE_EQ(estimate.color.fx / guess.color.fx, estimate.color.fy / guess.color.fy);
  EXPECT_LT(LargestDisplacementPx(scene.truth, estimate.color, estimate.color_from_depth), 1.0);
  EXPECT_GT(LargestDisplacementPx(scene.truth, guess.color, guess.color_from_depth), 20.0);
}

// Silhouettes grown by 2 px, as a Kinect v1's are: without the inset the focal length comes out
// too small (the edges on both sides of every disc lie outwards); with it, right.
TEST(EdgeAlignmentTest, SeparatesTheFocalLengthFromGrownSilhouettes) {
  const Scene scene = MakeScene(2);
  RgbdCalibration guess = scene.truth;
  guess.color = guess.depth;
  guess.color_from_depth = Rigid3d::Identity();
  EdgeAlignmentOptions options;
  const std::vector<EdgeFrame> frames = Frames(scene, guess, options);
  const ColorCameraEstimate estimate = EstimateColorCamera(frames, guess, options);
  EXPECT_NEAR(estimate.color.fx, 530.0, 0.01 * 530.0);
  EXPECT_NEAR(estimate.silhouette_inset_px, 2.0, 0.6);
  options.max_inset_px = 0.0;
  const ColorCameraEstimate without = EstimateColorCamera(frames, guess, options);
  EXPECT_LT(without.score, estimate.score);
}

// The real Azure Kinect frame (../shared/data/devices/azure_kinect_single_frame): 640x576 depth
// beside 1280x720 colour, both with the rational distortion of the factory calibration, 3.2 cm and
// 5 degrees apart (issue 25, item 1). Read through the dataset's rig files, the factory extrinsic
// must put the depth silhouettes on the colour edges, clearly better than the identity, the
// inverse, or the same rig with its distortion ignored.
TEST(EdgeAlignmentTest, TheAzureKinectFactoryCalibrationPutsDepthEdgesOnColourEdges) {
  const auto dataset = Dataset::Open("../shared/data/devices/azure_kinect_single_frame");
  ASSERT_TRUE(dataset.ok()) << dataset.status();
  const RgbdCalibration& rig = dataset->calibration();
  ASSERT_EQ(rig.source, "dataset");
  ASSERT_FALSE(rig.depth_registered_to_color);
  ASSERT_EQ(rig.depth.width, 640);
  ASSERT_EQ(rig.color.width, 1280);
  ASSERT_NEAR(rig.depth.distortion[5], 0.8897, 1e-4);  // k4: the rational model was read
  const auto frame = dataset->LoadFrame(0);
  ASSERT_TRUE(frame.ok()) << frame.status();

  EdgeAlignmentOptions options;
  options.edges.max_gap_px = 2;  // time of flight: the 1-2 mixed pixels along silhouettes are invalid
  auto score = [&](const RgbdCalibration& calibration, const Rigid3d& color_from_depth, long* used) {
    const std::vector<EdgeFrame> frames = {MakeEdgeFrame(frame->depth, frame->color, calibration, options)};
    return EdgeAlignmentScore(frames, calibration.color, color_from_depth, /*fine=*/true, used);
  };
  long used = 0;
  const double factory = score(rig, rig.color_from_depth, &used);
  const double identity = score(rig, Rigid3d::Identity(), nullptr);
  const double inverse = score(rig, rig.color_from_depth.inverse(), nullptr);
  RgbdCalibration pinhole = rig;
  pinhole.color = rig.color.WithoutDistortion();
  pinhole.depth = rig.depth.WithoutDistortion();
  const double no_distortion = score(pinhole, rig.color_from_depth, nullptr);
  RecordProperty("factory", std::to_string(factory));
  RecordProperty("identity", std::to_string(identity));
  RecordProperty("inverse", std::to_string(inverse));
  RecordProperty("no_distortion", std::to_string(no_distortion));
  std::cout << "Azure Kinect edge score (mean colour gradient at " << used << " projected depth edges): factory "
            << factory << ", identity " << identity << ", inverse " << inverse << ", distortion ignored "
            << no_distortion << "\n";
  // Measured: 289 edges; factory 45.2, identity 27.1, inverse 12.6, distortion ignored 39.7 (the
  // data README's check, with depth edges found differently: 41.8, 27.8, 24.0).
  EXPECT_GT(used, 150);
  EXPECT_GT(factory, 1.4 * identity);
  EXPECT_GT(factory, 1.4 * inverse);
  EXPECT_GT(factory, 1.08 * no_distortion);
}

}  // namespace
}  // namespace rgbd

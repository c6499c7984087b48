#include "worker/dense/plane_sweep.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <opencv2/imgproc.hpp>
#include <vector>

#include "tests/testing/synthetic_scene.h"
#include "worker/dense/dense_enhancement.h"

namespace rgbd {
namespace {

// A camera at `position` looking along world +x (camera x = world -y, camera y
// = world -z).
Rigid3d LookingAlongX(const Eigen::Vector3d& position) {
  Eigen::Matrix3d rotation;
  rotation.col(0) = Eigen::Vector3d(0, -1, 0);
  rotation.col(1) = Eigen::Vector3d(0, 0, -1);
  rotation.col(2) = Eigen::Vector3d(1, 0, 0);
  Rigid3d pose = Rigid3d::Identity();
  pose.linear() = rotation;
  pose.translation() = position;
  return pose;
}

testing::SyntheticSceneOptions WallScene() {
  testing::SyntheticSceneOptions scene;
  scene.room_min = Eigen::Vector3d(-1.0, -2.0, 0.0);
  scene.room_max = Eigen::Vector3d(3.0, 2.0, 2.5);  // the wall facing the cameras is at x = 3
  scene.texture_scale = 0.3;
  scene.texture_octaves = 4;
  return scene;
}

struct Views {
  std::vector<DenseView> views;
  std::vector<double> true_depth_of_reference;  // row-major, working level
};

Views MakeViews(const testing::SyntheticScene& scene, const std::vector<Rigid3d>& poses) {
  Views out;
  const RgbdCalibration calibration = scene.calibration();
  for (size_t i = 0; i < poses.size(); ++i) {
    KeyFrameView key_frame;
    const RgbdFrame frame = scene.Render(poses[i], static_cast<int>(i));
    key_frame.color = frame.color;
    key_frame.world_from_camera = poses[i];
    absl::StatusOr<DenseView> view = PrepareDenseView(key_frame, calibration, 1, 10.0);
    EXPECT_TRUE(view.ok()) << view.status();
    out.views.push_back(*view);
  }
  const PinholeCamera& camera = out.views[0].camera;
  for (int v = 0; v < camera.height; ++v) {
    for (int u = 0; u < camera.width; ++u) {
      const Eigen::Vector3d ray((u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, 1.0);
      const Eigen::Vector3d direction = poses[0].rotation() * ray.normalized();
      const double distance = scene.CastRay(poses[0].translation(), direction);
      out.true_depth_of_reference.push_back(distance > 0 ? distance / ray.norm() : 0.0);
    }
  }
  return out;
}

TEST(PlaneSweepTest, RecoversTheWallWithinItsUncertainty) {
  const testing::SyntheticScene scene(WallScene());
  const std::vector<Rigid3d> poses = {LookingAlongX({0.0, 0.0, 1.25}), LookingAlongX({0.0, 0.15, 1.25}),
                                      LookingAlongX({0.0, -0.15, 1.25}), LookingAlongX({0.0, 0.0, 1.4})};
  const Views views = MakeViews(scene, poses);
  PlaneSweepOptions options;
  options.depth_min = 0.8;
  options.depth_max = 8.0;
  PlaneSweepWorkspace workspace;
  const absl::StatusOr<DenseDepthMap> map =
      PlaneSweepDepth(views.views[0], {&views.views[1], &views.views[2], &views.views[3]}, options, &workspace);
  ASSERT_TRUE(map.ok()) << map.status();
  const int width = map->depth.cols, height = map->depth.rows;
  int matched = 0, within_3_sigma = 0;
  std::vector<double> relative_errors;
  for (int v = 0; v < height; ++v) {
    for (int u = 0; u < width; ++u) {
      const float z = map->depth.at<float>(v, u);
      const double truth = views.true_depth_of_reference[v * width + u];
      if (z <= 0.0f || truth <= 0.0) continue;
      ++matched;
      const double error = std::abs(z - truth);
      within_3_sigma += error <= 3.0 * map->sigma.at<float>(v, u) ? 1 : 0;
      relative_errors.push_back(error / truth);
    }
  }
  EXPECT_EQ(matched, map->matched_pixels);
  // Most of the textured view is matched (borders and flat windows are not).
  EXPECT_GT(matched, 0.6 * width * height);
  std::nth_element(relative_errors.begin(), relative_errors.begin() + relative_errors.size() / 2,
                   relative_errors.end());
  EXPECT_LT(relative_errors[relative_errors.size() / 2], 0.01);
  // The uncertainty model holds: >= 90 % of the depths are within 3 sigma of
  // the truth.
  EXPECT_GT(within_3_sigma, 0.9 * matched);
}

// A match mask restricts the sweep to its pixels (and the work to where their windows reach) and
// gives there the depths of the full sweep: the window sums of a run start from its own first
// window instead of sliding in from the image border, so they agree to float rounding.
TEST(PlaneSweepTest, MaskedSweepGivesTheFullSweepsDepthsInsideTheMask) {
  const testing::SyntheticScene scene(WallScene());
  const std::vector<Rigid3d> poses = {LookingAlongX({0.0, 0.0, 1.25}), LookingAlongX({0.0, 0.15, 1.25}),
                                      LookingAlongX({0.0, -0.15, 1.25})};
  const Views views = MakeViews(scene, poses);
  PlaneSweepOptions options;
  options.depth_min = 0.8;
  options.depth_max = 8.0;
  PlaneSweepWorkspace workspace;
  const std::vector<const DenseView*> neighbours = {&views.views[1], &views.views[2]};
  const absl::StatusOr<DenseDepthMap> full = PlaneSweepDepth(views.views[0], neighbours, options, &workspace);
  ASSERT_TRUE(full.ok()) << full.status();
  const int width = full->depth.cols, height = full->depth.rows;
  cv::Mat mask(height, width, CV_8UC1, cv::Scalar(0));
  cv::rectangle(mask, cv::Rect(width / 8, height / 4, width / 4, height / 3), cv::Scalar(255), cv::FILLED);
  cv::circle(mask, cv::Point(3 * width / 4, height / 2), height / 5, cv::Scalar(255), cv::FILLED);
  const absl::StatusOr<DenseDepthMap> masked = PlaneSweepDepth(views.views[0], neighbours, options, &workspace, mask);
  ASSERT_TRUE(masked.ok()) << masked.status();
  int in_mask_full = 0, in_mask_masked = 0, agreeing = 0, outside = 0;
  for (int v = 0; v < height; ++v) {
    for (int u = 0; u < width; ++u) {
      const float z_full = full->depth.at<float>(v, u), z_masked = masked->depth.at<float>(v, u);
      if (mask.at<uint8_t>(v, u) == 0) {
        outside += z_masked > 0.0f ? 1 : 0;
        continue;
      }
      in_mask_full += z_full > 0.0f ? 1 : 0;
      in_mask_masked += z_masked > 0.0f ? 1 : 0;
      agreeing += z_full > 0.0f && std::abs(z_masked - z_full) <= 1e-4f * z_full ? 1 : 0;
    }
  }
  EXPECT_EQ(outside, 0);
  EXPECT_EQ(masked->matched_pixels, in_mask_masked);
  ASSERT_GT(in_mask_full, 0.15 * width * height);
  EXPECT_GT(agreeing, 0.99 * in_mask_full);
  EXPECT_NEAR(in_mask_masked, in_mask_full, 0.01 * in_mask_full);
  cv::Mat wrong_size(height / 2, width, CV_8UC1, cv::Scalar(255));
  EXPECT_FALSE(PlaneSweepDepth(views.views[0], neighbours, options, &workspace, wrong_size).ok());
}

TEST(PlaneSweepTest, SensorDepthBoundsTheSearch) {
  const testing::SyntheticScene scene(WallScene());
  const std::vector<Rigid3d> poses = {LookingAlongX({0.0, 0.0, 1.25}), LookingAlongX({0.0, 0.15, 1.25}),
                                      LookingAlongX({0.0, -0.15, 1.25})};
  Views views = MakeViews(scene, poses);
  // A sensor depth 10 % too far over the left half: the search may not leave
  // its band there.
  DenseView& reference = views.views[0];
  const int width = reference.camera.width, height = reference.camera.height;
  reference.sensor_depth = cv::Mat(height, width, CV_32FC1, cv::Scalar(0));
  for (int v = 0; v < height; ++v) {
    for (int u = 0; u < width / 2; ++u) {
      reference.sensor_depth.at<float>(v, u) = static_cast<float>(1.1 * views.true_depth_of_reference[v * width + u]);
    }
  }
  PlaneSweepOptions options;
  options.depth_min = 0.8;
  options.depth_max = 8.0;
  options.prior_band_relative = 0.03;
  PlaneSweepWorkspace workspace;
  const absl::StatusOr<DenseDepthMap> map =
      PlaneSweepDepth(reference, {&views.views[1], &views.views[2]}, options, &workspace);
  ASSERT_TRUE(map.ok()) << map.status();
  int bounded = 0, free_matched = 0;
  for (int v = 0; v < height; ++v) {
    for (int u = 0; u < width; ++u) {
      const float z = map->depth.at<float>(v, u);
      if (z <= 0.0f) continue;
      if (u < width / 2) {
        const float prior = reference.sensor_depth.at<float>(v, u);
        EXPECT_NEAR(z, prior, 0.0301 * prior) << u << "," << v;
        ++bounded;
      } else {
        ++free_matched;
      }
    }
  }
  EXPECT_GT(free_matched, 0);
  EXPECT_GT(bounded, 0);
}

// Looking down at the floor (a glancing plane) with the slanted plane families on: the floor is
// still recovered to < 1 % (median) and as completely as with fronto-parallel planes alone. (No
// gain here: at 15 cm baselines a 7x7 half-resolution window sees well under a pixel of disparity
// change across it; the slants matter for wider baselines and windows.)
TEST(PlaneSweepTest, SlantedPlanesRecoverAGlancingFloor) {
  const testing::SyntheticScene scene(WallScene());
  auto pitched = [](const Eigen::Vector3d& position) {
    Rigid3d pose = LookingAlongX(position);
    pose.linear() = Eigen::AngleAxisd(35.0 * M_PI / 180.0, Eigen::Vector3d::UnitY()).toRotationMatrix() * pose.linear();
    return pose;
  };
  const std::vector<Rigid3d> poses = {pitched({0.0, 0.0, 1.25}), pitched({0.0, 0.15, 1.25}),
                                      pitched({0.0, -0.15, 1.25}), pitched({0.1, 0.0, 1.25})};
  const Views views = MakeViews(scene, poses);
  auto accurate_matches = [&](double slant_deg, double* median_error) {
    PlaneSweepOptions options;
    options.depth_min = 0.8;
    options.depth_max = 8.0;
    options.slant_deg = slant_deg;
    PlaneSweepWorkspace workspace;
    const absl::StatusOr<DenseDepthMap> map =
        PlaneSweepDepth(views.views[0], {&views.views[1], &views.views[2], &views.views[3]}, options, &workspace);
    EXPECT_TRUE(map.ok()) << map.status();
    int accurate = 0;
    std::vector<double> errors;
    for (int v = 0; v < map->depth.rows; ++v) {
      for (int u = 0; u < map->depth.cols; ++u) {
        const float z = map->depth.at<float>(v, u);
        const double truth = views.true_depth_of_reference[v * map->depth.cols + u];
        if (z <= 0.0f || truth <= 0.0) continue;
        errors.push_back(std::abs(z - truth) / truth);
        accurate += errors.back() < 0.01 ? 1 : 0;
      }
    }
    std::nth_element(errors.begin(), errors.begin() + errors.size() / 2, errors.end());
    *median_error = errors[errors.size() / 2];
    return accurate;
  };
  double fronto_median = 0.0, slanted_median = 0.0;
  const int fronto = accurate_matches(0.0, &fronto_median);
  const int slanted = accurate_matches(50.0, &slanted_median);
  std::printf("pixels within 1 %%: fronto %d (median %.4f), slanted %d (median %.4f)\n", fronto, fronto_median, slanted,
              slanted_median);
  EXPECT_GT(slanted, 0.95 * fronto);
  EXPECT_GT(fronto, 0.3 * views.views[0].camera.width * views.views[0].camera.height);
  EXPECT_LT(slanted_median, 0.01);
}

// A fronto-parallel wall at depth `wall_z` painted with texture(x, y) (wall coordinates, metres), seen
// by a camera translated by (tx, 0, 0) from the reference (identity pose): rendered analytically
// with 4x4 supersampling, so the test controls the texture exactly.
DenseView AnalyticWallView(const PinholeCamera& camera, double tx, double wall_z,
                           const std::function<double(double, double)>& texture) {
  DenseView view;
  view.camera = camera;
  view.world_from_camera = Rigid3d::Identity();
  view.world_from_camera.translation() = Eigen::Vector3d(tx, 0, 0);
  view.grey = cv::Mat(camera.height, camera.width, CV_32FC1);
  for (int v = 0; v < camera.height; ++v) {
    for (int u = 0; u < camera.width; ++u) {
      double sum = 0.0;
      for (int s = 0; s < 16; ++s) {
        const double su = u + (s % 4 + 0.5) / 4.0 - 0.5, sv = v + (s / 4 + 0.5) / 4.0 - 0.5;
        sum += texture((su - camera.cx) / camera.fx * wall_z + tx, (sv - camera.cy) / camera.fy * wall_z);
      }
      view.grey.at<float>(v, u) = static_cast<float>(sum / 16.0);
    }
  }
  return view;
}

// Value noise: random grey levels on a `cell` grid, bilinearly interpolated (a unique texture).
std::function<double(double, double)> ValueNoise(double cell) {
  auto lattice = [](int i, int j) {
    uint32_t h = static_cast<uint32_t>(i) * 73856093u ^ static_cast<uint32_t>(j) * 19349663u;
    h = (h ^ (h >> 13)) * 1274126177u;
    return 40.0 + 170.0 * ((h >> 8) & 0xFFFF) / 65535.0;
  };
  return [=](double x, double y) {
    const double gx = x / cell, gy = y / cell;
    const int i = static_cast<int>(std::floor(gx)), j = static_cast<int>(std::floor(gy));
    const double a = gx - i, b = gy - j;
    return (1 - a) * ((1 - b) * lattice(i, j) + b * lattice(i, j + 1)) +
           a * ((1 - b) * lattice(i + 1, j) + b * lattice(i + 1, j + 1));
  };
}

struct ConfidenceSummary {
  int matched = 0;
  double median_ratio = 0.0;
  int passing = 0;  // matches that pass the default gates (ratio, predicted sigma)
};

// Sweeps the reference against two neighbours 10 cm left and right of it and summarises the
// confidence of its matches.
ConfidenceSummary SweepWall(const std::function<double(double, double)>& texture) {
  PinholeCamera camera = PinholeCamera().Scaled(1);
  const double wall_z = 2.0;
  const DenseView reference = AnalyticWallView(camera, 0.0, wall_z, texture);
  const DenseView left = AnalyticWallView(camera, -0.1, wall_z, texture);
  const DenseView right = AnalyticWallView(camera, 0.1, wall_z, texture);
  PlaneSweepOptions options;
  options.depth_min = 0.8;
  options.depth_max = 8.0;
  PlaneSweepWorkspace workspace;
  const absl::StatusOr<DenseDepthMap> map = PlaneSweepDepth(reference, {&left, &right}, options, &workspace);
  EXPECT_TRUE(map.ok()) << map.status();
  ConfidenceSummary summary;
  if (!map.ok()) return summary;
  const DenseOptions gates;
  std::vector<float> ratios;
  for (int v = 0; v < camera.height; ++v) {
    for (int u = 0; u < camera.width; ++u) {
      const float z = map->depth.at<float>(v, u);
      if (z <= 0.0f) continue;
      ++summary.matched;
      const float ratio = map->cost_ratio.at<float>(v, u);
      ratios.push_back(ratio);
      summary.passing +=
          ratio <= gates.max_cost_ratio && map->sigma.at<float>(v, u) <= gates.max_relative_sigma * z ? 1 : 0;
    }
  }
  if (!ratios.empty()) {
    std::nth_element(ratios.begin(), ratios.begin() + ratios.size() / 2, ratios.end());
    summary.median_ratio = ratios[ratios.size() / 2];
  }
  std::printf("matched %d, median cost ratio %.3f, passing the default gates %d\n", summary.matched,
              summary.median_ratio, summary.passing);
  return summary;
}

TEST(PlaneSweepTest, UniqueTextureIsConfident) {
  const ConfidenceSummary unique = SweepWall(ValueNoise(0.01));
  EXPECT_GT(unique.matched, 20000);
  EXPECT_LT(unique.median_ratio, 0.5);  // one clear minimum
  EXPECT_GT(unique.passing, 0.8 * unique.matched);
}

TEST(PlaneSweepTest, RepeatedTextureIsAmbiguous) {
  // Vertical stripes with a period of 6 px at 2 m (f = 262 px): within the sweep's disparity range
  // (a 10 cm baseline moves a pixel by 3-33 px between 8 m and 0.8 m) every period is a minimum.
  const double period = 6.0 * 2.0 / 262.5;
  const ConfidenceSummary stripes =
      SweepWall([period](double x, double) { return 128.0 + 60.0 * std::sin(2.0 * M_PI * x / period); });
  EXPECT_GT(stripes.median_ratio, 0.8);  // several near-equal minima
  EXPECT_LT(stripes.passing, 0.2 * std::max(1, stripes.matched));
}

TEST(PlaneSweepTest, TextureAlongTheBaselineOnlyCarriesNoDepth) {
  // Horizontal stripes seen with a horizontal baseline: every plane matches equally well, the
  // gradient energy along the epipolar lines is ~0, so the predicted sigma is huge.
  const ConfidenceSummary along =
      SweepWall([](double, double y) { return 128.0 + 60.0 * std::sin(2.0 * M_PI * y / 0.05); });
  EXPECT_LT(along.passing, 0.05 * std::max(1, along.matched) + 1);
}

// A rolling-shutter image: row v shows the scene from `pose` turned by exp(w tau(v)), tau(v) =
// (v / (h - 1) - 0.5) readout, rendered in blocks of 4 rows. PrepareDenseView with the angular
// velocity and the readout must bring it back to the global-shutter image at the middle row's time.
TEST(PlaneSweepTest, RollingShutterCorrectionRestoresTheGlobalShutterImage) {
  const testing::SyntheticScene scene(WallScene());
  const RgbdCalibration calibration = scene.calibration();
  const Rigid3d pose = LookingAlongX({0.0, 0.0, 1.25});
  const Eigen::Vector3d w(0.3, 1.0, 0.2);  // rad/s in the camera frame (~60 deg/s)
  const double readout = 0.03;
  const int height = calibration.color.height, block = 4;
  cv::Mat rolling;
  for (int v0 = 0; v0 < height; v0 += block) {
    const double tau = ((v0 + 0.5 * (block - 1)) / (height - 1) - 0.5) * readout;
    Rigid3d turned = pose;
    turned.linear() = pose.rotation() * Eigen::AngleAxisd(w.norm() * tau, w.normalized()).toRotationMatrix();
    const RgbdFrame frame = scene.Render(turned, 0);
    if (rolling.empty()) rolling = cv::Mat(frame.color.size(), frame.color.type());
    frame.color.rowRange(v0, std::min(height, v0 + block)).copyTo(rolling.rowRange(v0, std::min(height, v0 + block)));
  }
  KeyFrameView global_frame;
  global_frame.color = scene.Render(pose, 0).color;
  global_frame.world_from_camera = pose;
  KeyFrameView rolling_frame = global_frame;
  rolling_frame.color = rolling;
  rolling_frame.angular_velocity = w;
  const absl::StatusOr<DenseView> truth = PrepareDenseView(global_frame, calibration, 1, 10.0);
  const absl::StatusOr<DenseView> corrected = PrepareDenseView(rolling_frame, calibration, 1, 10.0, readout);
  const absl::StatusOr<DenseView> uncorrected = PrepareDenseView(rolling_frame, calibration, 1, 10.0, 0.0);
  ASSERT_TRUE(truth.ok() && corrected.ok() && uncorrected.ok());
  // Mean absolute grey difference to the global-shutter image, away from the borders.
  auto difference = [&](const DenseView& view) {
    const cv::Rect inner(16, 16, truth->grey.cols - 32, truth->grey.rows - 32);
    cv::Mat diff;
    cv::absdiff(view.grey(inner), truth->grey(inner), diff);
    return cv::mean(diff)[0];
  };
  const double before = difference(*uncorrected), after = difference(*corrected);
  std::printf("mean |grey difference| to the global shutter: uncorrected %.2f, corrected %.2f\n", before, after);
  EXPECT_LT(after, 0.5 * before);
}

TEST(PlaneSweepTest, RejectsBadInput) {
  PlaneSweepWorkspace workspace;
  DenseView reference;
  reference.camera = PinholeCamera().Scaled(1);
  reference.grey = cv::Mat(240, 320, CV_32FC1, cv::Scalar(0));
  EXPECT_FALSE(PlaneSweepDepth(reference, {}, PlaneSweepOptions(), &workspace).ok());
  DenseView wrong_size = reference;
  wrong_size.grey = cv::Mat(100, 100, CV_32FC1, cv::Scalar(0));
  EXPECT_FALSE(PlaneSweepDepth(reference, {&wrong_size}, PlaneSweepOptions(), &workspace).ok());
  DenseView same_centre = reference;
  EXPECT_FALSE(PlaneSweepDepth(reference, {&same_centre}, PlaneSweepOptions(), &workspace).ok());
  PlaneSweepOptions bad;
  bad.depth_max = bad.depth_min;
  std::string why;
  EXPECT_FALSE(bad.Check(&why));
  EXPECT_FALSE(why.empty());
}

}  // namespace
}  // namespace rgbd

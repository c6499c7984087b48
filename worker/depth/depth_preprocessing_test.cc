#include "worker/depth/depth_preprocessing.h"

#include <cmath>

#include <gtest/gtest.h>

namespace rgbd {
namespace {

PinholeCamera DistortedCamera() {
  PinholeCamera camera;
  camera.width = 320;
  camera.height = 240;
  camera.fx = 260.0;
  camera.fy = 258.0;
  camera.cx = 159.3;
  camera.cy = 127.6;
  camera.distortion = {0.2624, -0.9531, -0.0054, 0.0026, 1.1633};  // TUM Freiburg 1
  return camera;
}

RgbdCalibration CalibrationFor(const PinholeCamera& camera) {
  RgbdCalibration calibration;
  calibration.color = camera;
  calibration.depth = camera;
  calibration.depth_units_per_metre = 5000.0;
  return calibration;
}

// Raw depth of the plane n . X = d seen by `camera` (exact through the distortion model).
cv::Mat RenderPlane(const PinholeCamera& camera, const Eigen::Vector3d& normal, double distance) {
  cv::Mat depth(camera.height, camera.width, CV_16UC1, cv::Scalar(0));
  for (int v = 0; v < camera.height; ++v) {
    for (int u = 0; u < camera.width; ++u) {
      const Eigen::Vector3d ray = camera.Unproject(Eigen::Vector2d(u, v), 1.0);
      const double z = distance / normal.dot(ray);
      if (z > 0) depth.at<uint16_t>(v, u) = static_cast<uint16_t>(std::round(z * 5000.0));
    }
  }
  return depth;
}

TEST(RayTableTest, RaysReprojectToTheirPixelThroughTheDistortionModel) {
  const PinholeCamera camera = DistortedCamera();
  const RayTable rays(camera);
  double worst = 0.0;
  for (int v = 0; v < camera.height; v += 7) {
    for (int u = 0; u < camera.width; u += 7) {
      const Eigen::Vector3d point = 1.7 * rays.Ray(u, v).cast<double>();
      const Eigen::Vector2d pixel = camera.Project(point);
      worst = std::max(worst, (pixel - Eigen::Vector2d(u, v)).norm());
      const Eigen::Vector2f fast = ProjectToPixel(camera, point.cast<float>());
      EXPECT_NEAR(fast.x(), pixel.x(), 1e-3);
      EXPECT_NEAR(fast.y(), pixel.y(), 1e-3);
    }
  }
  EXPECT_LT(worst, 1e-3);
  // Distortion moves the corner rays away from the pinhole rays.
  const Eigen::Vector3f corner = rays.Ray(0, 0);
  EXPECT_GT(std::abs(corner.x() - (0 - camera.cx) / camera.fx), 1e-3);
}

TEST(DepthPreprocessingTest, RawDepthToMetresAppliesTheValidityRange) {
  cv::Mat raw = (cv::Mat_<uint16_t>(1, 4) << 0, 250, 5000, 30000);  // 0, 0.05, 1, 6 m
  cv::Mat metres;
  RawDepthToMetres(raw, 5000.0, 0.1, 4.0, &metres);
  EXPECT_EQ(metres.type(), CV_32FC1);
  EXPECT_EQ(metres.at<float>(0, 0), 0.0f);
  EXPECT_EQ(metres.at<float>(0, 1), 0.0f);
  EXPECT_FLOAT_EQ(metres.at<float>(0, 2), 1.0f);
  EXPECT_EQ(metres.at<float>(0, 3), 0.0f);
}

class PlaneTest : public ::testing::TestWithParam<int> {};  // bilateral diameter

TEST_P(PlaneTest, PlaneGivesPlanarVerticesAndItsNormalOnEveryLevel) {
  const PinholeCamera camera = DistortedCamera();
  const Eigen::Vector3d normal = Eigen::Vector3d(0.3, -0.2, 1.0).normalized();
  const double distance = 1.5;
  RgbdFrame frame;
  frame.depth = RenderPlane(camera, normal, distance);
  DepthPreprocessOptions options;
  options.bilateral_diameter = GetParam();
  auto preprocessor = DepthPreprocessor::Create(CalibrationFor(camera), options);
  ASSERT_TRUE(preprocessor.ok()) << preprocessor.status();
  DepthPyramid pyramid;
  ASSERT_TRUE(preprocessor->Process(frame, &pyramid).ok());
  ASSERT_EQ(pyramid.num_levels(), 3);
  for (int level = 0; level < 3; ++level) {
    const DepthLevel& l = pyramid.levels[level];
    EXPECT_EQ(l.vertex_map.cols, camera.width >> level);
    EXPECT_EQ(l.vertex_map.rows, camera.height >> level);
    EXPECT_EQ(l.camera.width, camera.width >> level);
    EXPECT_NEAR(l.camera.fx, camera.fx / (1 << level), 1e-9);
    int checked = 0;
    double worst_distance = 0.0, worst_angle = 0.0, angle_sum = 0.0;
    for (int v = 0; v < l.vertex_map.rows; ++v) {
      for (int u = 0; u < l.vertex_map.cols; ++u) {
        const cv::Vec3f p = l.vertex_map.at<cv::Vec3f>(v, u);
        const cv::Vec3f n = l.normal_map.at<cv::Vec3f>(v, u);
        if (std::isnan(p[2]) || std::isnan(n[2])) continue;
        ++checked;
        const Eigen::Vector3d point(p[0], p[1], p[2]);
        worst_distance = std::max(worst_distance, std::abs(normal.dot(point) - distance));
        // Normals face the camera: -normal (the plane's normal points away from the origin).
        const double cosine = std::clamp(-normal.dot(Eigen::Vector3d(n[0], n[1], n[2])), -1.0, 1.0);
        worst_angle = std::max(worst_angle, std::acos(cosine) * 180.0 / M_PI);
        angle_sum += std::acos(cosine) * 180.0 / M_PI;
      }
    }
    EXPECT_GT(checked, 0.9 * l.vertex_map.total()) << "level " << level;
    EXPECT_LT(worst_distance, 0.001) << "level " << level;  // depth quantisation 0.2 mm
    // Depth quantisation (0.2 mm) tilts single normals by a few degrees; on average they are exact.
    EXPECT_LT(angle_sum / checked, 0.5) << "level " << level;
    EXPECT_LT(worst_angle, 6.0) << "level " << level;
  }
}

INSTANTIATE_TEST_SUITE_P(WithAndWithoutBilateral, PlaneTest, ::testing::Values(0, 5));

TEST(DepthPreprocessingTest, BilateralSmoothingKeepsHolesAndEdges) {
  const PinholeCamera camera = DistortedCamera();
  RgbdFrame frame;
  frame.depth = cv::Mat(camera.height, camera.width, CV_16UC1, cv::Scalar(5000));  // 1 m
  frame.depth(cv::Rect(160, 0, 160, 240)).setTo(10000);                           // 2 m, an edge
  frame.depth(cv::Rect(50, 50, 10, 10)).setTo(0);                                 // a hole
  DepthPreprocessOptions options;
  options.bilateral_diameter = 5;
  auto preprocessor = DepthPreprocessor::Create(CalibrationFor(camera), options);
  ASSERT_TRUE(preprocessor.ok());
  DepthPyramid pyramid;
  ASSERT_TRUE(preprocessor->Process(frame, &pyramid).ok());
  const cv::Mat& normals = pyramid.levels[0].normal_map;
  EXPECT_TRUE(std::isnan(normals.at<cv::Vec3f>(55, 55)[2]));    // hole stays invalid
  EXPECT_TRUE(std::isnan(normals.at<cv::Vec3f>(120, 160)[2]));  // no normal across the edge
  // Flat parts keep normals along the optical axis (no blending across the 1 m step).
  EXPECT_NEAR(normals.at<cv::Vec3f>(120, 157)[2], -1.0f, 1e-3f);
  EXPECT_NEAR(normals.at<cv::Vec3f>(120, 163)[2], -1.0f, 1e-3f);
}

TEST(DepthPreprocessingTest, NormalsFromDepthEqualNormalsFromVertices) {
  const PinholeCamera camera = DistortedCamera();
  const RayTable rays(camera);
  cv::Mat depth;
  RawDepthToMetres(RenderPlane(camera, Eigen::Vector3d(0.2, 0.4, 1.0).normalized(), 1.2), 5000.0, 0.1,
                   4.0, &depth);
  depth(cv::Rect(100, 80, 30, 20)).setTo(0.0f);  // a hole
  cv::Mat vertices, from_vertices, from_depth;
  ComputeVertexMap(depth, rays, &vertices);
  ComputeNormalMap(vertices, 0.05, &from_vertices);
  ComputeNormalMapFromDepth(depth, rays, 0.05, &from_depth);
  int valid = 0;
  for (int v = 0; v < depth.rows; ++v) {
    for (int u = 0; u < depth.cols; ++u) {
      const cv::Vec3f a = from_vertices.at<cv::Vec3f>(v, u), b = from_depth.at<cv::Vec3f>(v, u);
      ASSERT_EQ(std::isnan(a[2]), std::isnan(b[2])) << u << "," << v;
      if (std::isnan(a[2])) continue;
      ++valid;
      EXPECT_NEAR(a.dot(b), 1.0f, 1e-5f);
    }
  }
  EXPECT_GT(valid, 0.9 * depth.total());
  EXPECT_TRUE(std::isnan(from_depth.at<cv::Vec3f>(90, 115)[2]));
}

TEST(DepthPreprocessingTest, CoarseLevelsDoNotAverageAcrossDepthEdges) {
  cv::Mat depth = (cv::Mat_<float>(2, 4) << 1.0f, 3.0f, 2.0f, 2.0f, 1.0f, 3.0f, 0.0f, 2.2f);
  cv::Mat half;
  DownsampleDepth(depth, 0.05, &half);
  ASSERT_EQ(half.cols, 2);
  EXPECT_FLOAT_EQ(half.at<float>(0, 0), 1.0f);  // the far 3 m pixels are not mixed in
  EXPECT_FLOAT_EQ(half.at<float>(0, 1), 2.0f);  // the hole and the 2.2 m pixel are not either
}

TEST(DepthPreprocessingTest, IntensityPyramidAndGradients) {
  const PinholeCamera camera = DistortedCamera();
  RgbdFrame frame;
  frame.depth = RenderPlane(camera, Eigen::Vector3d::UnitZ(), 1.0);
  frame.color.create(camera.height, camera.width, CV_8UC3);
  for (int v = 0; v < camera.height; ++v) {
    for (int u = 0; u < camera.width; ++u) frame.color.at<cv::Vec3b>(v, u) = cv::Vec3b::all(u % 256);
  }
  auto preprocessor = DepthPreprocessor::Create(CalibrationFor(camera), {});
  ASSERT_TRUE(preprocessor.ok());
  DepthPyramid pyramid;
  ASSERT_TRUE(preprocessor->Process(frame, &pyramid).ok());
  for (int level = 0; level < 3; ++level) {
    const DepthLevel& l = pyramid.levels[level];
    ASSERT_TRUE(l.has_intensity());
    EXPECT_EQ(l.intensity.size(), l.vertex_map.size());
    // A ramp of 1/255 per full-resolution pixel: 2^level / 255 per pixel of this level.
    EXPECT_NEAR(l.intensity_dx.at<float>(l.intensity.rows / 2, l.intensity.cols / 2),
                (1 << level) / 255.0, 1e-4);
    EXPECT_NEAR(l.intensity_dy.at<float>(l.intensity.rows / 2, l.intensity.cols / 2), 0.0, 1e-5);
  }
}

TEST(DepthPreprocessingTest, UndistortedDepthOfAFrontoParallelPlaneIsFlat) {
  const PinholeCamera camera = DistortedCamera();
  RgbdFrame frame;
  frame.depth = RenderPlane(camera, Eigen::Vector3d::UnitZ(), 2.0);
  auto preprocessor = DepthPreprocessor::Create(CalibrationFor(camera), {});
  ASSERT_TRUE(preprocessor.ok());
  DepthPyramid pyramid;
  ASSERT_TRUE(preprocessor->Process(frame, &pyramid).ok());
  cv::Mat undistorted;
  preprocessor->UndistortDepth(pyramid.levels[0].depth, &undistorted);
  ASSERT_EQ(undistorted.size(), pyramid.levels[0].depth.size());
  int valid = 0;
  for (int v = 20; v < camera.height - 20; ++v) {
    for (int u = 20; u < camera.width - 20; ++u) {
      const float z = undistorted.at<float>(v, u);
      if (z == 0.0f) continue;
      ++valid;
      EXPECT_NEAR(z, 2.0f, 1e-3);
    }
  }
  EXPECT_GT(valid, 0.9 * (camera.width - 40) * (camera.height - 40));
}

TEST(DepthPreprocessingTest, PyramidFromExternalMaps) {
  PinholeCamera camera = DistortedCamera().WithoutDistortion();
  cv::Mat vertices(camera.height, camera.width, CV_32FC3), normals(camera.height, camera.width, CV_32FC3);
  for (int v = 0; v < camera.height; ++v) {
    for (int u = 0; u < camera.width; ++u) {
      const Eigen::Vector3d p = camera.Unproject(Eigen::Vector2d(u, v), 1.2);
      vertices.at<cv::Vec3f>(v, u) = cv::Vec3f(p.x(), p.y(), p.z());
      normals.at<cv::Vec3f>(v, u) = cv::Vec3f(0, 0, -1);
    }
  }
  DepthPyramid pyramid;
  ASSERT_TRUE(BuildPyramidFromMaps(vertices, normals, cv::Mat(), camera, 3, 0.05, &pyramid).ok());
  ASSERT_EQ(pyramid.num_levels(), 3);
  const DepthLevel& coarse = pyramid.levels[2];
  EXPECT_EQ(coarse.vertex_map.cols, camera.width / 4);
  EXPECT_EQ(coarse.CountValid(), static_cast<int>(coarse.vertex_map.total()));
  // The averaged vertex of a coarse pixel projects to that pixel of the coarse camera.
  const cv::Vec3f p = coarse.vertex_map.at<cv::Vec3f>(10, 20);
  const Eigen::Vector2d pixel = coarse.camera.Project(Eigen::Vector3d(p[0], p[1], p[2]));
  EXPECT_NEAR(pixel.x(), 20.0, 1e-3);
  EXPECT_NEAR(pixel.y(), 10.0, 1e-3);
  EXPECT_FALSE(BuildPyramidFromMaps(vertices, normals, cv::Mat(), DistortedCamera().Scaled(1), 3,
                                    0.05, &pyramid).ok());
}

TEST(DepthPreprocessingTest, RejectsBadInput) {
  const PinholeCamera camera = DistortedCamera();
  DepthPreprocessOptions bad;
  bad.depth_max = 0.05;
  EXPECT_FALSE(DepthPreprocessor::Create(CalibrationFor(camera), bad).ok());
  auto preprocessor = DepthPreprocessor::Create(CalibrationFor(camera), {});
  ASSERT_TRUE(preprocessor.ok());
  DepthPyramid pyramid;
  RgbdFrame frame;
  EXPECT_FALSE(preprocessor->Process(frame, &pyramid).ok());  // no depth
  frame.depth = cv::Mat(camera.height, camera.width, CV_32FC1, cv::Scalar(1.0));
  EXPECT_FALSE(preprocessor->Process(frame, &pyramid).ok());  // wrong type
  frame.depth = cv::Mat(10, 10, CV_16UC1, cv::Scalar(5000));
  EXPECT_FALSE(preprocessor->Process(frame, &pyramid).ok());  // wrong size
}

}  // namespace
}  // namespace rgbd

// Depth preprocessing for odometry and fusion: raw depth -> metres -> validity range -> per-pixel
// 3D points through the calibrated distortion model (Tang et al. 2016, eq. 9) -> edge-aware
// (bilateral) smoothing for normals (optional) -> vertex and normal maps -> a coarse-to-fine pyramid, with the
// grey intensity image and its gradients for a photometric term.
//
// Frames: every map is in the depth camera's frame (x right, y down, z forward, metres).
//
// Undistortion (eq. 9). The depth image is kept on its raw (distorted) pixel grid; instead of
// resampling it, every pixel (u, v) gets its undistorted ray r(u, v) = (x, y, 1), where (x, y) is
// eq. 2 inverted at ((u - cx) / fx, (v - cy) / fy). A measured depth z (along the optical axis)
// then gives the exact point z * r(u, v). The rays are computed once per camera and level
// (RayTable), so a frame costs one multiply per pixel. Projecting a point back into the grid applies
// eq. 2 forwards (ProjectToPixel), so both directions use the calibrated model.
//
// Pyramid. Level l has the pixel grid scaled by 2^-l: pixel centre u_l = (u_0 + 0.5) 2^-l - 0.5
// (PinholeCamera::Scaled), with the sensor's distortion kept because distortion acts on normalised
// coordinates. Coarse depth is the mean of the valid depths of each 2x2 block that lie within
// `pyramid_depth_jump` of the block's nearest valid depth (no averaging across depth edges).
//
// Buffers: a DepthPreprocessor owns its ray tables and scratch images; Process() writes into a
// caller-owned DepthPyramid whose cv::Mats are reallocated only when the image size changes, so the
// per-frame hot loop does not allocate.
#pragma once

#include <Eigen/Core>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "common/dataset/frame.h"
#include "common/geometry/camera.h"

namespace rgbd {

struct DepthPreprocessOptions {
  double depth_min = 0.1;  // metres; nearer depth is invalid
  double depth_max = 4.0;  // metres; further depth is invalid
  int pyramid_levels = 3;  // levels incl. full resolution (1..6)
  // Bilateral window for the depth that normals are computed from (pixels, odd; 0 = no smoothing).
  // Off by default: on TUM fr1/rpy it made the odometry worse (docs/odometry.md).
  int bilateral_diameter = 0;
  double bilateral_sigma_space = 2.0;   // bilateral spatial sigma, pixels
  double bilateral_sigma_depth = 0.03;  // bilateral range sigma, metres
  // Coarse levels average only depths within this of the block's nearest depth (metres).
  double pyramid_depth_jump = 0.05;
  // A normal is invalid where neighbouring depths differ by more than this fraction of the depth
  // (a depth edge, not a surface).
  double normal_max_depth_step = 0.05;
  bool compute_intensity = true;  // grey image + gradients (needs colour registered to depth)
  // The finest level's vertex and normal maps only at every stride-th row and column (the other
  // pixels NaN): enough for a frame that is only ever an ICP source sampled with that stride
  // (IcpOptions::stride_per_level[0]; frame-to-model tracking), at 1/stride^2 of the cost. The
  // depth and intensity stay complete. 1 = every pixel (a frame that may become a target).
  int finest_level_stride = 1;

  bool Check(std::string* why) const;
};

// Per-pixel undistorted rays of a camera (eq. 9): ray(u, v) = (x, y, 1), so that the point seen at
// pixel (u, v) with depth z (metres along the optical axis) is z * ray(u, v).
class RayTable {
 public:
  RayTable() = default;
  explicit RayTable(const PinholeCamera& camera);

  const PinholeCamera& camera() const { return camera_; }
  // CV_32FC2: (x, y) of the ray per pixel.
  const cv::Mat& rays() const { return rays_; }
  Eigen::Vector3f Ray(int u, int v) const {
    const cv::Vec2f& r = rays_.at<cv::Vec2f>(v, u);
    return {r[0], r[1], 1.0f};
  }

 private:
  PinholeCamera camera_;
  cv::Mat rays_;
};

// The camera of pyramid level `level`: pixel grid scaled by 2^-level, distortion kept.
PinholeCamera PyramidCamera(const PinholeCamera& camera, int level);

// Projects camera-frame points (z > 0) to continuous pixel coordinates of `camera`, applying eq. 2
// (with the rational terms) when the camera has distortion: PinholeCamera::Project in float, with
// the coefficients converted once, for hot loops (ICP, fusion, registration).
struct PixelProjector {
  explicit PixelProjector(const PinholeCamera& camera)
      : fx(static_cast<float>(camera.fx)),
        fy(static_cast<float>(camera.fy)),
        cx(static_cast<float>(camera.cx)),
        cy(static_cast<float>(camera.cy)),
        distorted(camera.HasDistortion()) {
    for (int i = 0; i < kDistortionCoefficients; ++i) k[i] = static_cast<float>(camera.distortion[i]);
  }

  Eigen::Vector2f operator()(const Eigen::Vector3f& point) const {
    const float inv_z = 1.0f / point.z();
    float x = point.x() * inv_z, y = point.y() * inv_z;
    if (distorted) {
      const float p1 = k[2], p2 = k[3];
      const float r2 = x * x + y * y;
      const float radial =
          (1.0f + r2 * (k[0] + r2 * (k[1] + r2 * k[4]))) / (1.0f + r2 * (k[5] + r2 * (k[6] + r2 * k[7])));
      const float xd = x * radial + 2.0f * p1 * x * y + p2 * (r2 + 2.0f * x * x);
      y = y * radial + p1 * (r2 + 2.0f * y * y) + 2.0f * p2 * x * y;
      x = xd;
    }
    return {fx * x + cx, fy * y + cy};
  }

  float fx, fy, cx, cy;
  float k[kDistortionCoefficients];  // OpenCV's order k1 k2 p1 p2 k3 k4 k5 k6
  bool distorted;
};

// One point through PixelProjector (callers that project many points keep a PixelProjector).
inline Eigen::Vector2f ProjectToPixel(const PinholeCamera& camera, const Eigen::Vector3f& point) {
  return PixelProjector(camera)(point);
}

// One level of a depth pyramid. Every map has the level's size; invalid pixels are 0 (depth) or
// NaN (vertex, normal).
struct DepthLevel {
  PinholeCamera camera;  // the level's camera (PyramidCamera), the grid the maps live on
  cv::Mat depth;         // CV_32FC1, metres along the optical axis, 0 = invalid
  cv::Mat vertex_map;    // CV_32FC3, points in the camera frame (metres), from the unsmoothed depth
  cv::Mat normal_map;    // CV_32FC3, unit normals (towards the camera), from the smoothed depth
  cv::Mat intensity;     // CV_32FC1 grey in [0, 1]; empty without intensity
  cv::Mat intensity_dx;  // CV_32FC1 d intensity / du (per pixel); empty without intensity
  cv::Mat intensity_dy;  // CV_32FC1 d intensity / dv (per pixel); empty without intensity

  bool has_intensity() const { return !intensity.empty(); }
  int CountValid() const;  // pixels with a valid vertex and normal
};

// A coarse-to-fine pyramid: levels[0] is full resolution.
struct DepthPyramid {
  std::vector<DepthLevel> levels;
  int num_levels() const { return static_cast<int>(levels.size()); }
};

// Converts raw depth units to metres (CV_32F), zeroing depth outside [depth_min, depth_max].
// Writes into *depth_m (reallocated only when the size changes).
void RawDepthToMetres(const cv::Mat& raw_depth, double units_per_metre, double depth_min, double depth_max,
                      cv::Mat* depth_m);

// Vertex map from depth and rays: vertex(u, v) = depth(u, v) * ray(u, v), NaN where depth is 0.
void ComputeVertexMap(const cv::Mat& depth_m, const RayTable& rays, cv::Mat* vertex_map, int stride = 1);

// Normals from a vertex map by central differences: n = (V(u+1) - V(u-1)) x (V(v+1) - V(v-1)),
// normalised and oriented towards the camera; NaN at borders, holes and depth edges (neighbour
// depths differing by more than max_depth_step * z).
void ComputeNormalMap(const cv::Mat& vertex_map, double max_depth_step, cv::Mat* normal_map);

// The same normals computed straight from a depth image and its rays (no vertex map is written):
// what Process() uses on the smoothed depth.
void ComputeNormalMapFromDepth(const cv::Mat& depth_m, const RayTable& rays, double max_depth_step, cv::Mat* normal_map,
                               int stride = 1);

// Halves a depth image: mean of the valid depths of each 2x2 block within `max_jump` metres of the
// block's nearest valid depth.
void DownsampleDepth(const cv::Mat& depth_m, double max_jump, cv::Mat* half);

// Builds a pyramid from externally supplied maps (e.g. a TSDF raycast, worker/fusion): level 0 takes
// the maps as they are (CV_32FC3, NaN = none) on `camera`'s grid; coarser levels average the valid
// vertices of each 2x2 block near the block's nearest one and renormalise the averaged normals.
// `intensity` (CV_32FC1 in [0, 1]) is optional.
absl::Status BuildPyramidFromMaps(const cv::Mat& vertex_map, const cv::Mat& normal_map, const cv::Mat& intensity,
                                  const PinholeCamera& camera, int num_levels, double max_jump, DepthPyramid* pyramid);

class DepthPreprocessor {
 public:
  // Fails when the options are out of range or the camera has no pixels.
  static absl::StatusOr<DepthPreprocessor> Create(const RgbdCalibration& calibration,
                                                  const DepthPreprocessOptions& options);

  const DepthPreprocessOptions& options() const { return options_; }
  const PinholeCamera& camera() const { return camera_; }
  const RayTable& rays(int level) const { return rays_[level]; }

  // Fills *pyramid from one frame. Fails when the depth image is missing, not CV_16UC1, or of
  // another size than the calibration's. Intensity is computed when compute_intensity is set, the
  // colour image is present with the same size and the depth is registered to the colour camera.
  absl::Status Process(const RgbdFrame& frame, DepthPyramid* pyramid);

  // Resamples a depth image in metres on the raw (distorted) grid to the undistorted pinhole camera
  // camera().WithoutDistortion() (nearest neighbour, so no depth is invented across edges), the
  // form worker/fusion's TsdfVolume::Integrate takes. Without distortion it copies.
  void UndistortDepth(const cv::Mat& depth_m, cv::Mat* undistorted) const;

 private:
  DepthPreprocessor() = default;

  DepthPreprocessOptions options_;
  PinholeCamera camera_;
  double units_per_metre_ = 5000.0;
  bool intensity_registered_ = true;
  std::vector<RayTable> rays_;
  cv::Mat undistort_map_x_, undistort_map_y_;  // CV_32FC1, pinhole pixel -> raw pixel
  // Scratch images, reused across frames.
  cv::Mat grey_u8_;
  std::vector<cv::Mat> smoothed_levels_;
};

}  // namespace rgbd

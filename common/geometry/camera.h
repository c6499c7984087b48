// Pinhole camera with the paper's distortion model (Tang et al. 2016, eq. 1-2).
//
// A point (X, Y, Z) in camera coordinates (x right, y down, z forward, metres) projects to the
// normalised point (x, y) = (X/Z, Y/Z), which is distorted by eq. 2 (Brown-Conrady, OpenCV's order
// k1, k2, p1, p2, k3), extended by OpenCV's rational model (k4, k5, k6 in the denominator), which
// the Azure Kinect's and many wide-angle depth cameras' factory calibrations use (issue 25):
//   r^2 = x^2 + y^2
//   s   = (1 + k1 r^2 + k2 r^4 + k3 r^6) / (1 + k4 r^2 + k5 r^4 + k6 r^6)
//   x_d = x s + 2 p1 x y + p2 (r^2 + 2 x^2)
//   y_d = y s + p1 (r^2 + 2 y^2) + 2 p2 x y
// and mapped to pixels by eq. 1: u = fx x_d + cx, v = fy y_d + cy. With k4 = k5 = k6 = 0 this is
// the paper's eq. 2 exactly.
#pragma once

#include <array>
#include <string>

#include <Eigen/Core>

#include "common/geometry/rigid3.h"

namespace rgbd {

// Distortion coefficients a camera carries, OpenCV's order k1 k2 p1 p2 k3 k4 k5 k6.
inline constexpr int kDistortionCoefficients = 8;

struct PinholeCamera {
  int width = 640;    // image width in pixels
  int height = 480;   // image height in pixels
  double fx = 525.0;  // focal length in pixels, x
  double fy = 525.0;  // focal length in pixels, y
  double cx = 319.5;  // principal point in pixels, x
  double cy = 239.5;  // principal point in pixels, y
  // Distortion coefficients in OpenCV's order: k1, k2, p1, p2, k3 (eq. 2), k4, k5, k6 (rational).
  // A list of five, as the paper's model and `rgbd calibrate` give it, leaves k4..k6 zero.
  std::array<double, kDistortionCoefficients> distortion = {};

  bool HasDistortion() const;
  // Applies eq. 2 to a normalised image point.
  Eigen::Vector2d Distort(const Eigen::Vector2d& normalized) const;
  // Inverts eq. 2 by Gauss-Newton on the 2x2 Jacobian (the fixed-point iteration of
  // cv::undistortPoints diverges near the corners of strongly distorted wide-angle cameras).
  Eigen::Vector2d Undistort(const Eigen::Vector2d& distorted_normalized) const;
  // Projects a camera-frame point to pixels, with distortion. Requires z > 0.
  Eigen::Vector2d Project(const Eigen::Vector3d& point_in_camera) const;
  // Back-projects pixel (u, v) with depth z (metres along the optical axis) to the camera frame
  // (the paper's eq. 9), undistorting the pixel first.
  Eigen::Vector3d Unproject(const Eigen::Vector2d& pixel, double depth) const;
  // The same camera with all distortion coefficients zero (the model of undistorted images).
  PinholeCamera WithoutDistortion() const;
  // The camera for images scaled by 2^-level (pyramid level), distortion dropped.
  PinholeCamera Scaled(int level) const;
  std::string ToString() const;
};

// A calibrated RGB-D sensor: the colour and depth (IR) cameras, the relation between them and the
// depth encoding. This is what `rgbd calibrate` writes and every pipeline stage reads.
struct RgbdCalibration {
  PinholeCamera color;
  PinholeCamera depth;
  // Maps points in the depth camera's frame to the colour camera's frame.
  Rigid3d color_from_depth = Rigid3d::Identity();
  // Raw depth units per metre (TUM: 5000, Redwood/7-Scenes: 1000).
  double depth_units_per_metre = 5000.0;
  // True when the depth images are already registered to the colour camera (pixel (u, v) of the
  // depth image looks along the same ray as pixel (u, v) of the colour image), as in TUM.
  bool depth_registered_to_color = true;
  // Affine depth-to-colour pixel correction of §3.3.1 (u_c, v_c) = A (u_d, v_d, 1), row-major 2x3;
  // identity when the depth is registered.
  std::array<double, 6> depth_to_color_affine = {1, 0, 0, 0, 1, 0};
  // Where these numbers came from (report.json "calibration", issue 25): "file" (a calibration
  // file given by the user), "dataset" (a file in the dataset), "published" (values published for
  // that camera or dataset, e.g. the TUM benchmark's per-sensor intrinsics), "fallback" (generic
  // defaults that may be wrong for this sensor); empty when the caller did not say.
  std::string source;
  std::string source_detail;  // one line for a person: which file, which published values
};

}  // namespace rgbd

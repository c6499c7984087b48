// Depth of a two-camera rig seen from its colour camera: the registration a Kinect v1 or an
// Azure Kinect in its "depth to colour" mode does on the device, for rigs whose depth arrives in the
// depth camera's own pixels (RgbdCalibration::depth_registered_to_color false; issue 25, "two
// cameras end to end").
//
// Every depth pixel is back-projected with the depth camera and its distortion (eq. 9), moved by
// color_from_depth, and projected into the colour camera with its distortion, i.e. onto the raw
// colour grid on which the key points are found; the nearest depth wins per colour pixel (a surface
// hides what lies behind it). Where the colour camera samples the scene more finely than the depth
// camera, each depth sample covers a block of colour pixels, so that the map has no holes between
// the projected samples.
#pragma once

#include <array>
#include <opencv2/core.hpp>

#include "common/geometry/camera.h"

namespace rgbd {

class DepthToColorMapper {
 public:
  // The depth camera's rays are computed once here (undistortion is iterative).
  explicit DepthToColorMapper(const RgbdCalibration& calibration);

  // raw_depth: CV_16UC1 of the depth camera's size, in calibration.depth_units_per_metre (0 = none).
  // *depth_in_color: CV_32FC1 of the colour camera's size, metres along the colour camera's axis,
  // 0 where no depth in [depth_min, depth_max] lands. Another input size gives an all-zero map.
  void Map(const cv::Mat& raw_depth, double depth_min, double depth_max, cv::Mat* depth_in_color) const;

  // The other direction, for fusing colour into the depth model: the colour image (CV_8UC3)
  // resampled onto the depth camera's raw grid, each depth pixel with depth in range taking the
  // colour pixel its point projects to (bilinear), (0, 0, 0) elsewhere: the colour a registered
  // sensor gives a depth pixel. Occlusion between the two cameras is not modelled (a surface that
  // the colour camera cannot see takes the colour of what hides it, as with a sensor's own
  // registration). Another input size gives an all-zero image.
  void ColorOnDepthGrid(const cv::Mat& raw_depth, const cv::Mat& color, double depth_min, double depth_max,
                        cv::Mat* color_on_depth) const;

  // Colour pixels per depth pixel along a row, at the image centres (>= 1: the splat's size).
  int splat_size() const { return splat_; }

 private:
  RgbdCalibration calibration_;
  cv::Mat rays_;  // CV_32FC3: per depth pixel, the undistorted ray (x/z, y/z, 1)
  int splat_ = 1;
};

// The paper's depth-to-colour correction (§3.3.1, after Khoshelham and Elberink 2012): a sensor
// that registers its depth to colour itself leaves a residual misalignment, which markers seen in
// both the IR and the colour image measure as an affine map (u_c, v_c) = A (u_d, v_d, 1)
// (worker/calibration/affine_correction.h fits it; RgbdCalibration::depth_to_color_affine stores
// it). The depth of pixel p_d moves to colour pixel A p_d: raw_depth (CV_16UC1) resampled
// nearest-neighbour (depth is never blended across an edge), 0 where nothing lands.
cv::Mat ApplyDepthToColorAffine(const cv::Mat& raw_depth, const std::array<double, 6>& affine);

// Whether the pipeline applies calibration.depth_to_color_affine: when it is not the identity
// and the sensor registers depth to colour itself. Unregistered rigs map depth through
// color_from_depth and both cameras (DepthToColorMapper), which the marker affine of a sensor's
// own registration does not describe.
bool AppliesDepthToColorAffine(const RgbdCalibration& calibration);

}  // namespace rgbd

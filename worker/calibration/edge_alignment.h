// The colour camera of a two-camera rig checked and estimated from the scan itself: the occluding
// contours of the depth image are silhouettes, and a silhouette is an edge of the colour image.
// Where the depth camera's rays, moved by color_from_depth and projected by the colour camera, put
// the depth edges onto strong colour gradients, the two cameras are consistent (issue 25, items 1
// and 3; issue 23: chess's colour camera is not the 585 px depth camera its dataset names).
//
// The score of a candidate colour camera is the mean colour-gradient magnitude (Sobel of the
// smoothed grey image) at the projected depth edges, over many frames. A wrong focal length,
// principal point or offset moves the projected edges off the colour edges, onto the flat surfaces
// beside them, and the score drops. It is the measure the data README uses for its coarse check.
//
// The estimate (EstimateColorCamera) maximises that score over the colour focal length (one for x
// and y: square pixels), the principal point and the translation of color_from_depth in the image
// plane, coarse to fine: a grid over focal length and horizontal shift (the two that a default
// guess gets most wrong), then coordinate search with shrinking steps, first on images smoothed
// by `coarse_blur_px` (a wide basin) and then by `fine_blur_px` (a sharp peak). Principal point
// and translation differ only through parallax, i.e. where the scan has depth edges at several
// depths; the rotation of color_from_depth stays as given (a small rotation is a principal-point
// shift to first order).
#pragma once

#include <Eigen/Core>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <vector>

#include "common/geometry/camera.h"
#include "common/geometry/rigid3.h"

namespace rgbd {

struct DepthEdgeOptions {
  double depth_min = 0.3;  // metres; sensor depth outside [min, max] is not an edge
  double depth_max = 4.0;
  // A pixel is on an occluding contour when its neighbour (4 directions) is farther by at least
  // max(min_jump_m, min_jump_relative * z): the near side of a depth discontinuity. The edge point
  // is half a pixel towards that neighbour (where the silhouette runs), at the near depth; a pixel
  // with several farther neighbours gives one point per direction.
  double min_jump_m = 0.1;
  double min_jump_relative = 0.05;
  // Time-of-flight sensors (the Azure Kinect) invalidate the mixed pixels along a silhouette, so
  // the far side lies across a gap of invalid (0) pixels: the neighbour compared is then the first
  // valid pixel within 1 + max_gap_px steps. The edge point stays half a pixel out from the near
  // pixel. 0: only the direct neighbour (structured light, whose gaps are shadows beside, not on,
  // the silhouette).
  int max_gap_px = 0;
  int pixel_stride = 1;  // look at every Nth pixel in x and y
};

// A silhouette point of the depth image, back-projected into the depth camera's frame (metres,
// eq. 9 with the depth camera's distortion), and the displacement of one depth pixel outwards
// (towards the farther side) at its depth.
struct DepthEdge {
  Eigen::Vector3d point;
  Eigen::Vector3d outward;
};

// One frame's evidence: its depth edges and its colour-gradient images.
struct EdgeFrame {
  std::vector<DepthEdge> edges;
  cv::Mat coarse_gradient;  // CV_32FC1, colour camera's size
  cv::Mat fine_gradient;
};

struct EdgeAlignmentOptions {
  DepthEdgeOptions edges;
  double coarse_blur_px = 3.0;  // Gaussian sigma before the Sobel of the coarse stage
  double fine_blur_px = 1.0;
  // The search around the initial colour camera.
  double focal_range = 0.15;      // +- this share of the initial focal length (grid stage)
  double focal_grid_step = 0.01;  // share
  double shift_range_px = 24.0;   // +- horizontal principal-point shift (grid stage)
  double shift_grid_step_px = 4.0;
  double max_translation_m = 0.06;  // the image-plane translation stays within this of the initial
  // Structured-light depth (Kinect v1) grows every foreground silhouette by a few pixels (its
  // correlation window straddles the edge). A growth moves the edges on both sides of an object
  // outwards, which a smaller focal length imitates in part, so it is estimated too: the edge
  // points move inwards by `inset` depth pixels, 0 <= inset <= max_inset_px (0 = not estimated).
  double max_inset_px = 4.0;
  int max_rounds = 200;  // coordinate-search rounds per stage
};

// The silhouette points of the depth discontinuities of `raw_depth` (CV_16UC1, calibration.depth's
// size, calibration.depth_units_per_metre), back-projected with the depth camera.
std::vector<DepthEdge> FindDepthEdges(const cv::Mat& raw_depth, const RgbdCalibration& calibration,
                                      const DepthEdgeOptions& options);

// Gradient magnitude of a BGR (or grey) image after a Gaussian blur of `blur_px` (CV_32FC1).
cv::Mat ColorGradientMagnitude(const cv::Mat& color, double blur_px);

// Builds a frame's evidence from its raw depth and colour images.
EdgeFrame MakeEdgeFrame(const cv::Mat& raw_depth, const cv::Mat& color, const RgbdCalibration& calibration,
                        const EdgeAlignmentOptions& options);

// Mean gradient (bilinear) at the projections of every frame's edges through color_from_depth and
// `color` (with its distortion); edges that leave the image or fall behind the camera do not count.
// `fine` picks the fine or the coarse gradient. *used (optional) receives the edges counted.
// `inset_px` moves every edge point inwards by that many depth pixels first.
double EdgeAlignmentScore(const std::vector<EdgeFrame>& frames, const PinholeCamera& color,
                          const Rigid3d& color_from_depth, bool fine, long* used = nullptr, double inset_px = 0.0);

struct ColorCameraEstimate {
  PinholeCamera color;  // fx = fy scaled together, cx, cy; distortion as given
  Rigid3d color_from_depth = Rigid3d::Identity();
  double silhouette_inset_px = 0.0;  // the depth silhouettes' growth (EdgeAlignmentOptions::max_inset_px)
  double initial_score = 0.0;        // fine score of the calibration given (no inset)
  double score = 0.0;                // fine score of the estimate
  long edges = 0;                    // edges counted at the estimate
  int evaluations = 0;
};

// {fx, fy, cx, cy, color_from_depth_translation}: a colour camera as the tool and report.json's
// calibration.edge_check print it.
nlohmann::json ColorCameraJson(const PinholeCamera& color, const Rigid3d& color_from_depth);

// Maximises EdgeAlignmentScore over the colour camera, the translation of color_from_depth and the
// silhouettes' inset, starting from `initial` (see the file comment).
ColorCameraEstimate EstimateColorCamera(const std::vector<EdgeFrame>& frames, const RgbdCalibration& initial,
                                        const EdgeAlignmentOptions& options);

}  // namespace rgbd

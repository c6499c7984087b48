// Direct photometric refinement of the relative pose of two key frames (Steinbrücker et al. 2011;
// Kerl et al. 2013, "DVO"), so the plane sweep's epipolar geometry is consistent to a fraction of a
// pixel even where the given poses are not (motion-capture noise, timing, the registration's
// residual): at a few centimetres of baseline a 0.3 degree rotation error is as large as the whole
// disparity of a point 2 m away.
//
// The reference's pixels x_i with sensor depth z_i (and a grey gradient) give points
// X_i = z_i K^-1 x_i. With the neighbour's pose n_from_r = exp(xi) T, the residual
//   r_i = a J(pi(K, n_from_r X_i)) + b - I(x_i)
// (I, J the grey images, (a, b) a gain and offset re-fitted by least squares each iteration, pi the
// pinhole projection) is minimised by Gauss-Newton with Huber weights over xi = (omega, v) (the
// twist order of ExpSe3), coarse to fine over an image pyramid. The correction is rejected (the
// initial pose returned) when it exceeds the bounds, too few pixels remain, or the robust RMS of
// the residual does not drop.
#pragma once

#include <string>

#include "common/geometry/rigid3.h"
#include "worker/dense/plane_sweep.h"

namespace rgbd {

struct PoseRefinementOptions {
  int levels = 2;                 // pyramid levels over the views' working level
  int iterations = 12;            // Gauss-Newton iterations per level
  int pixel_stride = 2;           // use every n-th reference pixel in x and y
  double min_gradient = 6.0;      // grey levels per pixel; flatter pixels carry no information
  int min_pixels = 300;           // fewer usable pixels: no refinement
  double huber_grey = 8.0;        // Huber threshold of the residual, grey levels
  double max_rotation_deg = 3.0;  // larger corrections are rejected
  double max_translation_m = 0.05;
  // Refine the translation too (6 DOF). Off: rotation only (see above).
  bool refine_translation = false;
  bool Check(std::string* why) const;
};

struct PoseRefinementReport {
  bool refined = false;      // the correction was accepted
  int pixels = 0;            // residuals at the finest level
  double initial_rms = 0.0;  // robust residual RMS (grey levels) before / after, finest level
  double final_rms = 0.0;
  double rotation_change_deg = 0.0;
  double translation_change_m = 0.0;
};

// n_from_r refined (or `n_from_r` itself when refinement is rejected). `reference.sensor_depth`
// supplies the depths; both views' grey images are on the same camera grid.
Rigid3d RefineRelativePose(const DenseView& reference, const DenseView& neighbour, const Rigid3d& n_from_r,
                           const PoseRefinementOptions& options, PoseRefinementReport* report = nullptr);

}  // namespace rgbd

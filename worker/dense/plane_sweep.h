// Multi-view dense matching of registered colour key frames by plane sweep (Collins 1996; Gallup
// et al. 2007): the dense RGB model of the paper's §3.4.4, where Tang et al. used CMPMVS.
//
// A reference view gets a depth map from its neighbours. Hypotheses are fronto-parallel planes
// z = d_k of the reference camera, spaced uniformly in inverse depth rho = 1 / d so that successive
// planes move a reference pixel by at most `max_disparity_step_px` in the neighbour with the
// longest baseline; with slant_deg > 0, four more plane families whose normals are tilted about the
// camera's x and y axes. With the normal n scaled to n_z = 1, a pixel with ray r = K_r^-1 x meets
// plane k at 1 / z = rho_k (n . r), and plane k maps a reference pixel x (homogeneous,
// undistorted) into neighbour n by the plane-induced homography
//   H_nk = K_n (R_nr + t_nr n^T rho_k) K_r^-1,
// with (R_nr, t_nr) = n_from_r = (world_from_n)^-1 world_from_r. The neighbour's grey image is
// sampled bilinearly there and compared with the reference by zero-mean normalised cross
// correlation over a (2 r + 1)^2 window (robust to gain and offset changes of auto-exposure):
//   ZNCC = cov(I, J) / sqrt(var(I) var(J)),   cost_n = 1 - ZNCC in [0, 2].
// The pixel's cost at a plane is the mean of its `views_in_cost` lowest neighbour costs (occlusion
// in the others is tolerated). The best (plane, normal) is refined to sub-plane precision by a
// parabola through the costs at k - 1, k, k + 1 of the same normal.
//
// Depth prior: where the depth sensor measured d (and `use_depth_prior`), only the planes within
// d (1 +- prior_band_relative) (and one more on each side, for the parabola) are tested, and the
// refined depth is clamped to that band, so the RGB depth there never strays from the sensor's.
//
// Confidence of a match (docs/dense.md, "Confidence"):
//  - uniqueness: `cost_ratio` = (c1 + c0) / (c2 + c0), c1 the best cost, c2 the lowest cost of
//    another local minimum of the pixel's cost curve more than `uniqueness_exclusion_planes` away
//    (both at their parabola vertex, so the plane grid's sampling phase does not decide; 0 when
//    there is no other minimum) and c0 = uniqueness_cost_floor (cost differences below the
//    ZNCC noise level say nothing). A white
//    wall or a repeated pattern has several near-equal minima (ratio near 1); a unique match has
//    one clear minimum (ratio near 0). Gated later (DenseOptions::max_cost_ratio).
//  - predicted depth sigma, the stereo error model: the disparity error along the epipolar line
//    (Kanade & Okutomi 1994, the least-squares match of a window) is
//      sigma_px^2 = disparity_sigma_px^2 + sigma_e^2 / (E_epi * views),
//    with E_epi = sum over the window of (grad I . e)^2, the reference's gradient energy along the
//    epipolar direction e of the best neighbour (texture where it matters: a window with only
//    horizontal edges gives no disparity information for a horizontal baseline), sigma_e^2 =
//    2 cost var(I) the residual noise that a ZNCC cost implies (ZNCC ~ 1 - sigma_e^2 / (2 var(I))
//    for J = I + noise), views = views_in_cost, and disparity_sigma_px a floor (sweep discretisation,
//    interpolation, residual pose error). It maps to depth through the exact disparity rate of
//    the best neighbour at the pixel, |d x_n / d rho| (pixels per 1/m, which carries the baseline
//    and the triangulation angle: a point straight ahead of the neighbour's motion has rate 0):
//      sigma_z = z^2 sigma_px / |d x_n / d rho|.
// Cost: pixels x neighbours x planes x normals; one call never allocates per pixel (the buffers
// live in a PlaneSweepWorkspace, one per thread). Units: metres, pixels of the working level.
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "common/geometry/camera.h"
#include "common/geometry/rigid3.h"

namespace rgbd {

struct PlaneSweepOptions {
  double depth_min = 0.4;              // metres, the nearest plane
  double depth_max = 12.0;             // metres, the farthest plane
  double max_disparity_step_px = 1.0;  // plane spacing, pixels of disparity at the longest baseline
  int min_planes = 24;                 // plane count bounds
  int max_planes = 192;
  // 0: fronto-parallel planes only. Otherwise 4 more plane families whose normals are tilted by
  // this angle about the camera's x axis (floors, ceilings) and y axis (side walls), each swept
  // over the same depths at the image centre (5x the cost).
  double slant_deg = 0.0;
  int window_radius = 3;                     // ZNCC window (2 r + 1)^2, working-level pixels
  double min_window_std = 3.0;               // grey levels (0..255); flatter windows are not matched
  double max_cost = 0.4;                     // matches with a higher aggregated 1 - ZNCC are dropped
  int views_in_cost = 2;                     // neighbours averaged per pixel (the best ones)
  bool use_depth_prior = true;               // bound the search by the sensor's depth where it exists
  double prior_band_relative = 0.03;         // +- band around the sensor depth (share of the depth)
  double disparity_sigma_px = 0.25;          // floor of the disparity error (pixels), see above
  double uniqueness_exclusion_planes = 2.0;  // other minima nearer than this are the same valley
  double uniqueness_cost_floor = 0.05;       // added to both costs of the ratio (noise level)
  bool Check(std::string* why) const;
};

// One key frame prepared for matching, at the working level, undistorted.
struct DenseView {
  PinholeCamera camera;  // pinhole (no distortion) of the working level
  Rigid3d world_from_camera = Rigid3d::Identity();
  cv::Mat grey;          // CV_32FC1, 0..255
  cv::Mat color;         // CV_8UC3 BGR
  cv::Mat sensor_depth;  // CV_32FC1 metres along the optical axis, 0 = no
                         // measurement
};

// A depth map of a reference view (same grid as its DenseView).
struct DenseDepthMap {
  cv::Mat depth;           // CV_32FC1 metres, 0 = no depth
  cv::Mat sigma;           // CV_32FC1 metres (sigma_z above), 0 where no depth
  cv::Mat cost;            // CV_32FC1 aggregated 1 - ZNCC at the chosen plane
  cv::Mat cost_ratio;      // CV_32FC1 best / second local-minimum cost (0: no other minimum)
  cv::Mat views;           // CV_8UC1 views agreeing, the reference included (consistent maps only)
  int planes = 0;          // hypotheses tested
  int matched_pixels = 0;  // pixels with a depth
};

// Buffers reused between PlaneSweepDepth() calls of one thread, so the
// per-pixel loops never allocate (they are re-created only when the image size
// or neighbour count changes).
struct PlaneSweepWorkspace {
  cv::Mat mean_ref, std_ref;  // reference window statistics (CV_32FC1)
  cv::Mat warped, warped_sq, product,
      valid;  // one neighbour at one plane (CV_32FC1)
  cv::Mat sum_warped, sum_warped_sq, sum_product, sum_valid,
      row_sums;                         // window sums
  std::vector<cv::Mat> neighbour_cost;  // per neighbour, 1 - ZNCC at the current plane
  cv::Mat best_cost, cost_before, cost_after, previous_cost, previous_cost2;  // sweep state (CV_32FC1)
  cv::Mat minimum_cost, minimum_index, second_minimum;                  // local minima of the cost curve (CV_32FC1)
  cv::Mat gradient, sum_gxx, sum_gyy, sum_gxy;                          // reference gradient energy (CV_32FC1)
  cv::Mat best_plane, best_neighbour, best_normal, plane_lo, plane_hi;  // sweep state (CV_32SC1)
};

// The depth map of `reference` from `neighbours` (at least one; all on grids of
// the same size). With a `match_mask` (CV_8UC1 of the reference's size, non-zero = match), only
// those pixels are matched and the warps, window sums and costs are computed only where a masked
// pixel's window reaches (per-row runs), so the cost follows the masked area: the dense stage
// matches only what the depth model does not explain (DenseOptions::match_only_unexplained).
// Empty: every pixel. Fails on empty or mismatched images and on invalid options.
absl::StatusOr<DenseDepthMap> PlaneSweepDepth(const DenseView& reference,
                                              const std::vector<const DenseView*>& neighbours,
                                              const PlaneSweepOptions& options, PlaneSweepWorkspace* workspace,
                                              const cv::Mat& match_mask = cv::Mat());

}  // namespace rgbd

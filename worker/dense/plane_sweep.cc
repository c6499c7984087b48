#include "worker/dense/plane_sweep.h"

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <limits>

namespace rgbd {
namespace {

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();
constexpr int kMaxNeighbours = 16;

// Column runs [begin, end) of one image row, and of every row.
using Runs = std::vector<std::pair<int, int>>;
using RowRuns = std::vector<Runs>;

// The runs of non-zero `mask` pixels (every pixel when empty) inside [r, width - r) x [r, height - r),
// the pixels whose (2 r + 1)^2 window stays inside the image (no other pixel is ever matched).
RowRuns MaskRuns(const cv::Mat& mask, int width, int height, int r) {
  RowRuns runs(height);
  for (int v = r; v + r < height; ++v) {
    if (mask.empty()) {
      if (r < width - r) runs[v].emplace_back(r, width - r);
      continue;
    }
    const uint8_t* m = mask.ptr<uint8_t>(v);
    for (int u = r; u < width - r;) {
      if (m[u] == 0) {
        ++u;
        continue;
      }
      const int begin = u;
      while (u < width - r && m[u] != 0) ++u;
      runs[v].emplace_back(begin, u);
    }
  }
  return runs;
}

// Per row w, the union of the runs of rows w - r .. w + r, each widened by `widen` columns on both
// sides (clamped to the image): where the windows of the masked pixels reach.
RowRuns VerticalUnion(const RowRuns& runs, int r, int widen, int width) {
  const int height = static_cast<int>(runs.size());
  RowRuns out(height);
  Runs all;
  for (int w = 0; w < height; ++w) {
    all.clear();
    for (int v = std::max(0, w - r); v <= std::min(height - 1, w + r); ++v) {
      for (const auto& [begin, end] : runs[v])
        all.emplace_back(std::max(0, begin - widen), std::min(width, end + widen));
    }
    std::sort(all.begin(), all.end());
    for (const auto& run : all) {
      if (!out[w].empty() && run.first <= out[w].back().second) {
        out[w].back().second = std::max(out[w].back().second, run.second);
      } else {
        out[w].push_back(run);
      }
    }
  }
  return out;
}

// Window sums of `in` over (2 r + 1)^2 (separable running sums, double accumulators in the row
// pass) at the pixels of `out_runs` (MaskRuns: windows inside the image), the row pass over
// `row_runs` (VerticalUnion(out_runs, r, 0)); `in` is read only where those windows reach.
// Other pixels of `out` are left as they were. `row_sums` is scratch of the same size.
void BoxSumRuns(const cv::Mat& in, int r, const RowRuns& row_runs, const RowRuns& out_runs, cv::Mat* row_sums,
                cv::Mat* out) {
  const int width = in.cols, height = in.rows;
  row_sums->create(height, width, CV_32FC1);
  out->create(height, width, CV_32FC1);
  for (int v = 0; v < height; ++v) {
    const float* src = in.ptr<float>(v);
    float* dst = row_sums->ptr<float>(v);
    for (const auto& [begin, end] : row_runs[v]) {
      double sum = 0.0;
      for (int u = begin - r; u <= begin + r; ++u) sum += src[u];
      for (int u = begin; u < end; ++u) {
        dst[u] = static_cast<float>(sum);
        if (u + 1 < end) sum += src[u + r + 1] - src[u - r];
      }
    }
  }
  // Vertical pass: summing the window's rows directly is cheap for small r and never allocates.
  for (int v = 0; v < height; ++v) {
    float* dst = out->ptr<float>(v);
    for (const auto& [begin, end] : out_runs[v]) {
      for (int u = begin; u < end; ++u) dst[u] = 0.0f;
      for (int dv = -r; dv <= r; ++dv) {
        const float* src = row_sums->ptr<float>(v + dv);
        for (int u = begin; u < end; ++u) dst[u] += src[u];
      }
    }
  }
}

// Window sums of `in` over (2 r + 1)^2 at every pixel; pixels whose window leaves the image get 0.
void BoxSum(const cv::Mat& in, int r, cv::Mat* row_sums, cv::Mat* out) {
  const RowRuns inner = MaskRuns(cv::Mat(), in.cols, in.rows, r);
  out->create(in.rows, in.cols, CV_32FC1);
  out->setTo(0.0f);
  BoxSumRuns(in, r, VerticalUnion(inner, r, 0, in.cols), inner, row_sums, out);
}

bool SameSize(const cv::Mat& a, const cv::Mat& b) { return a.rows == b.rows && a.cols == b.cols; }

// Window sums of the reference's gradient products (the structure tensor), for the gradient energy
// along an epipolar direction e: E = e^T [Sxx Sxy; Sxy Syy] e (central differences).
void GradientEnergySums(const cv::Mat& grey, int r, PlaneSweepWorkspace* ws) {
  const int width = grey.cols, height = grey.rows;
  cv::Mat products[3];
  for (cv::Mat& p : products) p = cv::Mat(height, width, CV_32FC1, cv::Scalar(0));
  for (int v = 1; v + 1 < height; ++v) {
    const float* up = grey.ptr<float>(v - 1);
    const float* row = grey.ptr<float>(v);
    const float* down = grey.ptr<float>(v + 1);
    float* xx = products[0].ptr<float>(v);
    float* yy = products[1].ptr<float>(v);
    float* xy = products[2].ptr<float>(v);
    for (int u = 1; u + 1 < width; ++u) {
      const float gx = 0.5f * (row[u + 1] - row[u - 1]), gy = 0.5f * (down[u] - up[u]);
      xx[u] = gx * gx;
      yy[u] = gy * gy;
      xy[u] = gx * gy;
    }
  }
  BoxSum(products[0], r, &ws->row_sums, &ws->sum_gxx);
  BoxSum(products[1], r, &ws->row_sums, &ws->sum_gyy);
  BoxSum(products[2], r, &ws->row_sums, &ws->sum_gxy);
}

// Whether the middle of three successive costs of a pixel's curve is a local minimum; NaN (no cost:
// outside the pixel's plane range or not matchable) counts as higher.
inline bool IsLocalMinimum(float before, float middle, float after) {
  return !std::isnan(middle) && (std::isnan(before) || middle < before) && (std::isnan(after) || middle <= after);
}

// The cost at the vertex of the parabola through three successive costs around a minimum (the
// middle one when a neighbour is missing), so minima sampled at different phases of the plane grid
// compare fairly.
inline float MinimumValue(float before, float middle, float after) {
  if (std::isnan(before) || std::isnan(after)) return middle;
  const float curvature = before - 2.0f * middle + after;
  if (!(curvature > 1e-6f)) return middle;
  return std::max(0.0f, middle - (before - after) * (before - after) / (8.0f * curvature));
}

// A local minimum (cost c at continuous plane index q) of one pixel's cost curve, kept as the lowest
// minimum (cost m1 at q1) and the lowest other minimum m2 more than `exclusion` planes from q1.
inline void AddMinimum(float c, float q, float exclusion, float* m1, float* q1, float* m2) {
  const bool same_valley = std::abs(q - *q1) <= exclusion;
  if (c < *m1) {
    if (!same_valley) *m2 = std::min(*m2, *m1);
    *m1 = c;
    *q1 = q;
  } else if (!same_valley && c < *m2) {
    *m2 = c;
  }
}

}  // namespace

bool PlaneSweepOptions::Check(std::string* why) const {
  auto fail = [why](const char* message) {
    if (why != nullptr) *why = message;
    return false;
  };
  if (!(depth_min > 0.0) || !(depth_max > depth_min)) return fail("need 0 < depth_min < depth_max");
  if (!(max_disparity_step_px > 0.0)) return fail("max_disparity_step_px must be positive");
  if (min_planes < 3 || max_planes < min_planes) return fail("need 3 <= min_planes <= max_planes");
  if (window_radius < 1 || window_radius > 15) return fail("window_radius must be in [1, 15]");
  if (slant_deg < 0.0 || slant_deg >= 80.0) return fail("slant_deg must be in [0, 80)");
  if (min_window_std < 0.0) return fail("min_window_std must be >= 0");
  if (!(max_cost > 0.0) || max_cost > 2.0) return fail("max_cost must be in (0, 2]");
  if (views_in_cost < 1 || views_in_cost > kMaxNeighbours) return fail("views_in_cost must be in [1, 16]");
  if (!(prior_band_relative > 0.0) || prior_band_relative >= 0.5)
    return fail("prior_band_relative must be in (0, 0.5)");
  if (!(disparity_sigma_px > 0.0)) return fail("disparity_sigma_px must be positive");
  if (uniqueness_exclusion_planes < 0.0 || !(uniqueness_cost_floor > 0.0)) return fail("bad uniqueness options");
  return true;
}

absl::StatusOr<DenseDepthMap> PlaneSweepDepth(const DenseView& reference,
                                              const std::vector<const DenseView*>& neighbours,
                                              const PlaneSweepOptions& options, PlaneSweepWorkspace* workspace,
                                              const cv::Mat& match_mask) {
  std::string why;
  if (!options.Check(&why)) return absl::InvalidArgumentError("PlaneSweepOptions: " + why);
  if (neighbours.empty()) return absl::InvalidArgumentError("plane sweep needs at least one neighbour");
  if (neighbours.size() > static_cast<size_t>(kMaxNeighbours)) {
    return absl::InvalidArgumentError("plane sweep takes at most 16 neighbours");
  }
  const cv::Mat& ref = reference.grey;
  if (ref.empty() || ref.type() != CV_32FC1) return absl::InvalidArgumentError("reference grey must be CV_32FC1");
  if (ref.cols != reference.camera.width || ref.rows != reference.camera.height) {
    return absl::InvalidArgumentError("reference grey does not match its camera");
  }
  for (const DenseView* n : neighbours) {
    if (n == nullptr || n->grey.type() != CV_32FC1 || !SameSize(n->grey, ref)) {
      return absl::InvalidArgumentError("neighbour grey images must be CV_32FC1 of the reference's size");
    }
  }
  const bool has_prior = options.use_depth_prior && !reference.sensor_depth.empty();
  if (has_prior && (reference.sensor_depth.type() != CV_32FC1 || !SameSize(reference.sensor_depth, ref))) {
    return absl::InvalidArgumentError("sensor depth must be CV_32FC1 of the grey image's size");
  }

  if (!match_mask.empty() && (match_mask.type() != CV_8UC1 || !SameSize(match_mask, ref))) {
    return absl::InvalidArgumentError("the match mask must be CV_8UC1 of the grey image's size");
  }

  const int width = ref.cols, height = ref.rows, r = options.window_radius;
  const double window_n = (2.0 * r + 1) * (2.0 * r + 1);
  PlaneSweepWorkspace& ws = *workspace;
  // Where work is done: the matched pixels (runs per row), the rows of the window sums' first pass,
  // and the warped pixels (every pixel a matched pixel's window reaches).
  const RowRuns match_runs = MaskRuns(match_mask, width, height, r);
  const RowRuns sum_runs = VerticalUnion(match_runs, r, 0, width);
  const RowRuns warp_runs = VerticalUnion(match_runs, r, r, width);

  // Neighbour geometry: n_from_r and the baselines.
  const int num_neighbours = static_cast<int>(neighbours.size());
  std::vector<Eigen::Matrix3d> rotation(num_neighbours);
  std::vector<Eigen::Vector3d> translation(num_neighbours);
  std::vector<double> baseline(num_neighbours);
  double max_baseline = 0.0;
  for (int i = 0; i < num_neighbours; ++i) {
    const Rigid3d n_from_r = neighbours[i]->world_from_camera.inverse() * reference.world_from_camera;
    rotation[i] = n_from_r.rotation();
    translation[i] = n_from_r.translation();
    baseline[i] = translation[i].norm();
    max_baseline = std::max(max_baseline, baseline[i]);
  }
  if (!(max_baseline > 1e-6)) return absl::InvalidArgumentError("the neighbours share the reference's centre");

  // Planes uniform in inverse depth, k = 0 the farthest.
  const double rho_min = 1.0 / options.depth_max, rho_max = 1.0 / options.depth_min;
  const double focal = 0.5 * (reference.camera.fx + reference.camera.fy);
  const double span_px = focal * max_baseline * (rho_max - rho_min);
  const int planes = std::clamp(static_cast<int>(std::ceil(span_px / options.max_disparity_step_px)) + 1,
                                options.min_planes, options.max_planes);
  const double rho_step = (rho_max - rho_min) / (planes - 1);

  // Reference window statistics; flat windows are never matched.
  ws.warped.create(height, width, CV_32FC1);
  ws.warped_sq.create(height, width, CV_32FC1);
  for (int v = 0; v < height; ++v) {
    const float* src = ref.ptr<float>(v);
    float* sq = ws.warped_sq.ptr<float>(v);
    for (int u = 0; u < width; ++u) sq[u] = src[u] * src[u];
  }
  BoxSum(ref, r, &ws.row_sums, &ws.sum_warped);
  BoxSum(ws.warped_sq, r, &ws.row_sums, &ws.sum_warped_sq);
  ws.mean_ref.create(height, width, CV_32FC1);
  ws.std_ref.create(height, width, CV_32FC1);
  const float min_var = static_cast<float>(options.min_window_std * options.min_window_std);
  for (int v = 0; v < height; ++v) {
    const float* s = ws.sum_warped.ptr<float>(v);
    const float* s2 = ws.sum_warped_sq.ptr<float>(v);
    float* mean = ws.mean_ref.ptr<float>(v);
    float* stdev = ws.std_ref.ptr<float>(v);
    for (int u = 0; u < width; ++u) {
      const bool inside = u >= r && u + r < width && v >= r && v + r < height;
      const float m = static_cast<float>(s[u] / window_n);
      const float var = static_cast<float>(s2[u] / window_n) - m * m;
      mean[u] = m;
      stdev[u] = inside && var >= min_var ? std::sqrt(var) : 0.0f;
    }
  }

  GradientEnergySums(ref, r, &ws);

  // Plane normals, scaled to n_z = 1 so plane k of normal n passes through (0, 0, 1 / rho_k) and a
  // pixel with ray r = K^-1 (u, v, 1) meets it at 1 / z = rho_k (n . r).
  std::vector<Eigen::Vector3d> normals = {Eigen::Vector3d(0, 0, 1)};
  if (options.slant_deg > 0.0) {
    const double t = std::tan(options.slant_deg * M_PI / 180.0);
    for (double sign : {-1.0, 1.0}) {
      normals.emplace_back(0, sign * t, 1);  // floors and ceilings
      normals.emplace_back(sign * t, 0, 1);  // side walls
    }
  }
  const double ref_fx = reference.camera.fx, ref_fy = reference.camera.fy;
  const double ref_cx = reference.camera.cx, ref_cy = reference.camera.cy;
  auto normal_dot_ray = [&](const Eigen::Vector3d& n, int u, int v) {
    return n.x() * (u - ref_cx) / ref_fx + n.y() * (v - ref_cy) / ref_fy + 1.0;
  };
  // Per-pixel plane range for normal n: the planes whose depth at the pixel lies in
  // [depth_min, depth_max], or in the band around the sensor depth (one plane of margin on each side
  // so the parabola has its neighbours).
  ws.plane_lo.create(height, width, CV_32SC1);
  ws.plane_hi.create(height, width, CV_32SC1);
  auto compute_ranges = [&](const Eigen::Vector3d& n) {
    for (int v = 0; v < height; ++v) {
      int* lo = ws.plane_lo.ptr<int>(v);
      int* hi = ws.plane_hi.ptr<int>(v);
      const float* d = has_prior ? reference.sensor_depth.ptr<float>(v) : nullptr;
      const uint8_t* matched = match_mask.empty() ? nullptr : match_mask.ptr<uint8_t>(v);
      for (int u = 0; u < width; ++u) {
        lo[u] = planes;
        hi[u] = -1;
        if (matched != nullptr && matched[u] == 0) continue;
        const double nr = normal_dot_ray(n, u, v);
        if (nr < 0.05) continue;  // the plane is seen edge-on or from behind
        double near_rho = rho_max, far_rho = rho_min;
        int margin = 0;
        if (d != nullptr && d[u] > 0.0f) {
          near_rho = 1.0 / (d[u] * (1.0 - options.prior_band_relative));
          far_rho = 1.0 / (d[u] * (1.0 + options.prior_band_relative));
          margin = 1;
        }
        lo[u] = std::max(0, static_cast<int>(std::floor((far_rho / nr - rho_min) / rho_step - 1e-9)) - margin);
        hi[u] = std::min(planes - 1, static_cast<int>(std::ceil((near_rho / nr - rho_min) / rho_step + 1e-9)) + margin);
        if (lo[u] > hi[u]) lo[u] = planes, hi[u] = -1;  // outside the sweep: no match
      }
    }
  };

  ws.best_cost.create(height, width, CV_32FC1);
  ws.best_cost.setTo(std::numeric_limits<float>::infinity());
  ws.cost_before.create(height, width, CV_32FC1);
  ws.cost_before.setTo(kNaN);
  ws.cost_after.create(height, width, CV_32FC1);
  ws.cost_after.setTo(kNaN);
  ws.previous_cost.create(height, width, CV_32FC1);
  ws.previous_cost.setTo(kNaN);
  ws.previous_cost2.create(height, width, CV_32FC1);
  ws.minimum_cost.create(height, width, CV_32FC1);
  ws.minimum_cost.setTo(std::numeric_limits<float>::infinity());
  ws.minimum_index.create(height, width, CV_32FC1);
  ws.minimum_index.setTo(-1e9f);
  ws.second_minimum.create(height, width, CV_32FC1);
  ws.second_minimum.setTo(std::numeric_limits<float>::infinity());
  const float exclusion = static_cast<float>(options.uniqueness_exclusion_planes);
  ws.best_plane.create(height, width, CV_32SC1);
  ws.best_plane.setTo(-1);
  ws.best_neighbour.create(height, width, CV_32SC1);
  ws.best_neighbour.setTo(-1);
  ws.best_normal.create(height, width, CV_32SC1);
  ws.best_normal.setTo(-1);
  ws.valid.create(height, width, CV_32FC1);
  ws.product.create(height, width, CV_32FC1);
  ws.neighbour_cost.resize(num_neighbours);
  for (cv::Mat& cost : ws.neighbour_cost) cost.create(height, width, CV_32FC1);

  const Eigen::Matrix3d k_ref_inv = [&] {
    Eigen::Matrix3d k;
    k << reference.camera.fx, 0, reference.camera.cx, 0, reference.camera.fy, reference.camera.cy, 0, 0, 1;
    return Eigen::Matrix3d(k.inverse());
  }();
  const int views_in_cost = std::min(options.views_in_cost, num_neighbours);

  for (int m = 0; m < static_cast<int>(normals.size()); ++m) {
    const Eigen::Vector3d& normal = normals[m];
    compute_ranges(normal);
    ws.previous_cost.setTo(kNaN);
    ws.previous_cost2.setTo(kNaN);
    // The continuous plane index of the fronto-parallel family that plane k of this normal gives
    // at a pixel, so minima of different normals are compared at the same depth.
    auto plane_index = [&](int k, int u, int v) {
      return m == 0
                 ? static_cast<float>(k)
                 : static_cast<float>(((rho_min + k * rho_step) * normal_dot_ray(normal, u, v) - rho_min) / rho_step);
    };
    for (int k = 0; k < planes; ++k) {
      const double rho = rho_min + k * rho_step;
      for (int i = 0; i < num_neighbours; ++i) {
        const DenseView& nb = *neighbours[i];
        Eigen::Matrix3d k_nb;
        k_nb << nb.camera.fx, 0, nb.camera.cx, 0, nb.camera.fy, nb.camera.cy, 0, 0, 1;
        // H = K_n (R + t n^T rho) K_r^-1.
        const Eigen::Matrix3d plane_part = rotation[i] + translation[i] * (rho * normal.transpose());
        const Eigen::Matrix3d h = k_nb * plane_part * k_ref_inv;
        const float max_x = static_cast<float>(width - 1), max_y = static_cast<float>(height - 1);
        for (int v = 0; v < height; ++v) {
          const float* ref_row = ref.ptr<float>(v);
          float* warped = ws.warped.ptr<float>(v);
          float* warped_sq = ws.warped_sq.ptr<float>(v);
          float* product = ws.product.ptr<float>(v);
          float* valid = ws.valid.ptr<float>(v);
          const Eigen::Vector3d step = h.col(0);
          for (const auto& [begin, end] : warp_runs[v]) {
            Eigen::Vector3d p = h * Eigen::Vector3d(begin, v, 1.0);
            for (int u = begin; u < end; ++u, p += step) {
              const float x = static_cast<float>(p.x() / p.z()), y = static_cast<float>(p.y() / p.z());
              if (!(p.z() > 0.0) || !(x >= 0.0f && y >= 0.0f && x <= max_x && y <= max_y)) {
                warped[u] = warped_sq[u] = product[u] = valid[u] = 0.0f;
                continue;
              }
              const int x0 = std::min(static_cast<int>(x), width - 2), y0 = std::min(static_cast<int>(y), height - 2);
              const float ax = x - x0, ay = y - y0;
              const float* row0 = nb.grey.ptr<float>(y0) + x0;
              const float* row1 = nb.grey.ptr<float>(y0 + 1) + x0;
              const float value =
                  (1 - ay) * ((1 - ax) * row0[0] + ax * row0[1]) + ay * ((1 - ax) * row1[0] + ax * row1[1]);
              warped[u] = value;
              warped_sq[u] = value * value;
              product[u] = value * ref_row[u];
              valid[u] = 1.0f;
            }
          }
        }
        BoxSumRuns(ws.warped, r, sum_runs, match_runs, &ws.row_sums, &ws.sum_warped);
        BoxSumRuns(ws.warped_sq, r, sum_runs, match_runs, &ws.row_sums, &ws.sum_warped_sq);
        BoxSumRuns(ws.product, r, sum_runs, match_runs, &ws.row_sums, &ws.sum_product);
        BoxSumRuns(ws.valid, r, sum_runs, match_runs, &ws.row_sums, &ws.sum_valid);
        for (int v = 0; v < height; ++v) {
          const float* sj = ws.sum_warped.ptr<float>(v);
          const float* sjj = ws.sum_warped_sq.ptr<float>(v);
          const float* sij = ws.sum_product.ptr<float>(v);
          const float* sv = ws.sum_valid.ptr<float>(v);
          const float* mean_i = ws.mean_ref.ptr<float>(v);
          const float* std_i = ws.std_ref.ptr<float>(v);
          float* cost = ws.neighbour_cost[i].ptr<float>(v);
          for (const auto& [begin, end] : match_runs[v])
            for (int u = begin; u < end; ++u) {
              cost[u] = kNaN;
              if (std_i[u] <= 0.0f || sv[u] < window_n - 0.5) continue;
              const float mean_j = static_cast<float>(sj[u] / window_n);
              const float var_j = static_cast<float>(sjj[u] / window_n) - mean_j * mean_j;
              if (var_j < min_var) continue;
              const float cov = static_cast<float>(sij[u] / window_n) - mean_i[u] * mean_j;
              cost[u] = 1.0f - cov / (std_i[u] * std::sqrt(var_j));
            }
        }
      }
      // Aggregate over the neighbours and update the running minimum.
      for (int v = 0; v < height; ++v) {
        const int* lo = ws.plane_lo.ptr<int>(v);
        const int* hi = ws.plane_hi.ptr<int>(v);
        float* best = ws.best_cost.ptr<float>(v);
        float* before = ws.cost_before.ptr<float>(v);
        float* after = ws.cost_after.ptr<float>(v);
        float* previous = ws.previous_cost.ptr<float>(v);
        float* previous2 = ws.previous_cost2.ptr<float>(v);
        float* minimum = ws.minimum_cost.ptr<float>(v);
        float* minimum_index = ws.minimum_index.ptr<float>(v);
        float* second = ws.second_minimum.ptr<float>(v);
        int* best_plane = ws.best_plane.ptr<int>(v);
        int* best_neighbour = ws.best_neighbour.ptr<int>(v);
        int* best_normal = ws.best_normal.ptr<int>(v);
        for (const auto& [begin, end] : match_runs[v])
          for (int u = begin; u < end; ++u) {
            float aggregated = kNaN;
            int lowest_neighbour = -1;
            if (k >= lo[u] && k <= hi[u]) {
              float lowest[kMaxNeighbours];
              int count = 0;
              for (int i = 0; i < num_neighbours; ++i) {
                const float c = ws.neighbour_cost[i].ptr<float>(v)[u];
                if (std::isnan(c)) continue;
                // Insertion into the sorted list of the lowest costs.
                int j = std::min(count, views_in_cost - 1);
                if (count == views_in_cost && c >= lowest[j]) continue;
                while (j > 0 && lowest[j - 1] > c) {
                  lowest[j] = lowest[j - 1];
                  --j;
                }
                lowest[j] = c;
                if (j == 0) lowest_neighbour = i;
                count = std::min(count + 1, views_in_cost);
              }
              if (count > 0) {
                float sum = 0.0f;
                for (int j = 0; j < count; ++j) sum += lowest[j];
                aggregated = sum / count;
              }
            }
            if (!std::isnan(aggregated) && aggregated < best[u]) {
              best[u] = aggregated;
              before[u] = previous[u];
              after[u] = kNaN;
              best_plane[u] = k;
              best_neighbour[u] = lowest_neighbour;
              best_normal[u] = m;
            } else if (best_normal[u] == m && best_plane[u] == k - 1) {
              after[u] = aggregated;
            }
            if (IsLocalMinimum(previous2[u], previous[u], aggregated)) {
              AddMinimum(MinimumValue(previous2[u], previous[u], aggregated), plane_index(k - 1, u, v), exclusion,
                         &minimum[u], &minimum_index[u], &second[u]);
            }
            previous2[u] = previous[u];
            previous[u] = aggregated;
          }
      }
    }
    // The last plane is a minimum when the curve still falls there.
    for (int v = 0; v < height; ++v) {
      const float* p1 = ws.previous_cost.ptr<float>(v);
      const float* p2 = ws.previous_cost2.ptr<float>(v);
      float* minimum = ws.minimum_cost.ptr<float>(v);
      float* minimum_index = ws.minimum_index.ptr<float>(v);
      float* second = ws.second_minimum.ptr<float>(v);
      for (int u = 0; u < width; ++u) {
        if (IsLocalMinimum(p2[u], p1[u], kNaN)) {
          AddMinimum(p1[u], plane_index(planes - 1, u, v), exclusion, &minimum[u], &minimum_index[u], &second[u]);
        }
      }
    }
  }

  DenseDepthMap result;
  result.planes = planes;
  result.depth = cv::Mat(height, width, CV_32FC1, cv::Scalar(0));
  result.sigma = cv::Mat(height, width, CV_32FC1, cv::Scalar(0));
  result.cost = cv::Mat(height, width, CV_32FC1, cv::Scalar(0));
  result.cost_ratio = cv::Mat(height, width, CV_32FC1, cv::Scalar(0));
  // Per neighbour: the epipole in the reference (homogeneous, K_r times the neighbour's centre in the
  // reference frame), for the epipolar direction of the gradient energy.
  std::vector<Eigen::Vector3d> epipole(num_neighbours);
  for (int i = 0; i < num_neighbours; ++i) {
    epipole[i] = k_ref_inv.inverse() * (-(rotation[i].transpose() * translation[i]));
  }
  const double views_used = views_in_cost;
  const float cost_floor = static_cast<float>(options.uniqueness_cost_floor);
  for (int v = 0; v < height; ++v) {
    const float* best = ws.best_cost.ptr<float>(v);
    const float* before = ws.cost_before.ptr<float>(v);
    const float* after = ws.cost_after.ptr<float>(v);
    const int* best_plane = ws.best_plane.ptr<int>(v);
    const int* best_neighbour = ws.best_neighbour.ptr<int>(v);
    const int* best_normal = ws.best_normal.ptr<int>(v);
    const float* prior_row = has_prior ? reference.sensor_depth.ptr<float>(v) : nullptr;
    float* depth = result.depth.ptr<float>(v);
    float* sigma = result.sigma.ptr<float>(v);
    float* cost = result.cost.ptr<float>(v);
    float* cost_ratio = result.cost_ratio.ptr<float>(v);
    const float* second = ws.second_minimum.ptr<float>(v);
    const float* std_i = ws.std_ref.ptr<float>(v);
    const float* gxx = ws.sum_gxx.ptr<float>(v);
    const float* gyy = ws.sum_gyy.ptr<float>(v);
    const float* gxy = ws.sum_gxy.ptr<float>(v);
    for (int u = 0; u < width; ++u) {
      const int k = best_plane[u];
      if (k < 0 || !(best[u] <= options.max_cost)) continue;
      const bool bounded = prior_row != nullptr && prior_row[u] > 0.0f;
      double offset = 0.0;
      if (!std::isnan(before[u]) && !std::isnan(after[u])) {
        const double curvature = before[u] - 2.0 * best[u] + after[u];
        if (curvature > 1e-6) offset = std::clamp(0.5 * (before[u] - after[u]) / curvature, -0.5, 0.5);
      } else if (!bounded) {
        continue;  // a minimum at the end of the whole sweep: the surface is
                   // outside it
      }
      const double rho = rho_min + (k + offset) * rho_step;
      double z = 1.0 / (rho * normal_dot_ray(normals[best_normal[u]], u, v));
      if (has_prior) {
        // The planes carry a margin of one on each side (for the parabola); the
        // depth itself stays inside the sensor's band.
        const float prior = reference.sensor_depth.at<float>(v, u);
        if (prior > 0.0f) {
          z = std::clamp(z, prior * (1.0 - options.prior_band_relative), prior * (1.0 + options.prior_band_relative));
        }
      }
      const int i = best_neighbour[u];
      if (i < 0) continue;
      // Epipolar direction at the pixel and the window's gradient energy along it.
      const Eigen::Vector3d& e = epipole[i];
      const double dx = e.z() * u - e.x(), dy = e.z() * v - e.y();
      const double norm_sq = dx * dx + dy * dy;
      if (!(norm_sq > 1e-12)) continue;  // at the epipole: no depth information
      const double energy = (dx * dx * gxx[u] + 2.0 * dx * dy * gxy[u] + dy * dy * gyy[u]) / norm_sq;
      // Disparity rate |d x_n / d rho| of the best neighbour: (X, Y, Z) = R ray + t rho.
      const Eigen::Vector3d ray((u - ref_cx) / ref_fx, (v - ref_cy) / ref_fy, 1.0);
      const Eigen::Vector3d p = rotation[i] * ray + translation[i] / z;
      const Eigen::Vector3d& t = translation[i];
      if (!(p.z() > 0.0)) continue;
      const double du = neighbours[i]->camera.fx * (t.x() * p.z() - p.x() * t.z()) / (p.z() * p.z());
      const double dv = neighbours[i]->camera.fy * (t.y() * p.z() - p.y() * t.z()) / (p.z() * p.z());
      const double rate = std::hypot(du, dv);
      if (!(rate > 1e-9)) continue;
      const double residual_var = 2.0 * best[u] * static_cast<double>(std_i[u]) * std_i[u];
      const double sigma_px = std::sqrt(options.disparity_sigma_px * options.disparity_sigma_px +
                                        residual_var / (std::max(energy, 1e-6) * views_used));
      depth[u] = static_cast<float>(z);
      sigma[u] = static_cast<float>(z * z * sigma_px / rate);
      cost[u] = best[u];
      cost_ratio[u] = std::isfinite(second[u])
                          ? std::min(1.0f, (ws.minimum_cost.at<float>(v, u) + cost_floor) / (second[u] + cost_floor))
                          : 0.0f;
      ++result.matched_pixels;
    }
  }
  return result;
}

}  // namespace rgbd

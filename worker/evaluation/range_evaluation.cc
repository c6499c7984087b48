#include "worker/evaluation/range_evaluation.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <mutex>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>
#include <thread>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "common/dataset/trajectory_io.h"
#include "common/util/status_macros.h"
#include "worker/export/draco_codec.h"
#include "worker/export/ply_io.h"
#include "worker/meshing/mesh_distance.h"

namespace rgbd {
namespace {

namespace fs = std::filesystem;

// One frame's error at one extra vertex.
struct Observation {
  uint32_t vertex = 0;
  uint32_t frame = 0;
  float error = 0.0f;         // along the ray, metres, positive = vertex behind the sensor's surface
  float sensor_depth = 0.0f;  // z of the sensor at that pixel, metres
};

// What one thread measured over its frames.
struct Partial {
  std::vector<Observation> observations;
  size_t reference_samples = 0;
  size_t hits_enhanced = 0;
  size_t hits_depth_only = 0;
  std::vector<float> hit_depths;        // sensor depth of the samples the enhanced mesh reproduces
  std::vector<float> reference_depths;  // sensor depth of every beyond-cut sample
  absl::Status status;
};

double Quantile(std::vector<double> values, double q) {
  if (values.empty()) return 0.0;
  const size_t k = static_cast<size_t>(q * static_cast<double>(values.size() - 1) + 0.5);
  std::nth_element(values.begin(), values.begin() + static_cast<std::ptrdiff_t>(k), values.end());
  return values[k];
}

double QuantileF(const std::vector<float>& values, double q) {
  return Quantile(std::vector<double>(values.begin(), values.end()), q);
}

// The frame's depth in metres on the undistorted pinhole grid of `camera` (nearest-neighbour
// remap, as the pipeline's fusion does, so no depth is interpolated across edges).
cv::Mat MetricDepth(const RgbdFrame& frame, const RgbdCalibration& calibration, const cv::Mat& map_x,
                    const cv::Mat& map_y) {
  cv::Mat metres;
  frame.depth.convertTo(metres, CV_32F, 1.0 / calibration.depth_units_per_metre);
  if (map_x.empty()) return metres;
  cv::Mat undistorted;
  cv::remap(metres, undistorted, map_x, map_y, cv::INTER_NEAREST, cv::BORDER_CONSTANT, 0);
  return undistorted;
}

}  // namespace

bool RangeEvalOptions::Check(std::string* why) const {
  if (!(beyond_m > 0.0)) {
    *why = "beyond_m must be > 0";
  } else if (!(sensor_depth_max_m > beyond_m)) {
    *why = "sensor_depth_max_m must be > beyond_m";
  } else if (!(match_tolerance_m > 0.0) || !(completeness_radius_m > 0.0) || !(visibility_tolerance_m >= 0.0)) {
    *why = "tolerances must be positive";
  } else if (!(noise_coefficient >= 0.0)) {
    *why = "noise_coefficient must be >= 0";
  } else if (max_frames < 1 || pixel_stride < 1 || zbuffer_cell_px < 1 || max_observations < 1) {
    *why = "max_frames, pixel_stride, zbuffer_cell_px and max_observations must be >= 1";
  } else if (!(max_association_dt > 0.0) || threads < 0) {
    *why = "max_association_dt must be > 0 and threads >= 0";
  } else if (!(band_width_m > 0.0)) {
    *why = "band_width_m must be > 0";
  } else {
    return true;
  }
  return false;
}

nlohmann::json RangeEvalResult::ToJson() const {
  nlohmann::json by_depth = nlohmann::json::array();
  for (const RangeEvalBand& band : bands) {
    by_depth.push_back({{"from_m", band.from_m},
                        {"to_m", band.to_m},
                        {"seen", band.seen},
                        {"error_signed_median_m", band.error_signed_median_m},
                        {"error_abs_median_m", band.error_abs_median_m},
                        {"error_abs_p90_m", band.error_abs_p90_m},
                        {"reference_samples", band.reference_samples},
                        {"completeness_5cm", band.completeness_5cm}});
  }
  return {{"beyond_m", beyond_m},
          {"frames_used", frames_used},
          {"extra_vertices", extra_vertices},
          {"seen_beyond_cut", seen_beyond_cut},
          {"error_signed_median_m", error_signed_median_m},
          {"error_abs_median_m", error_abs_median_m},
          {"error_abs_p90_m", error_abs_p90_m},
          {"error_rel_signed_median", error_rel_signed_median},
          {"error_rel_abs_median", error_rel_abs_median},
          {"within_3_sigma", within_3_sigma},
          {"reference_samples", reference_samples},
          {"completeness_5cm", completeness_5cm},
          {"completeness_depth_only_5cm", completeness_depth_only_5cm},
          {"max_range_m", max_range_m},
          {"reference_max_depth_m", reference_max_depth_m},
          {"by_depth", by_depth}};
}

std::string RangeEvalResult::ToText() const {
  std::ostringstream out;
  out << absl::StrFormat("beyond the cut at %.2f m, over %d frames:\n", beyond_m, frames_used);
  out << absl::StrFormat("  extra vertices (enhanced, not depth-only): %d, seen by the sensor beyond the cut: %d\n",
                         extra_vertices, seen_beyond_cut);
  out << absl::StrFormat(
      "  error along the ray: signed median %+.2f cm (%+.2f %% of depth), |error| median %.2f cm (%.2f %%), "
      "p90 %.2f cm; within 3 sigma: %.1f %%\n",
      100 * error_signed_median_m, 100 * error_rel_signed_median, 100 * error_abs_median_m, 100 * error_rel_abs_median,
      100 * error_abs_p90_m, 100 * within_3_sigma);
  out << absl::StrFormat(
      "  completeness within 5 cm of %d beyond-cut sensor samples: enhanced %.1f %%, depth-only %.1f %%\n",
      reference_samples, 100 * completeness_5cm, 100 * completeness_depth_only_5cm);
  out << absl::StrFormat("  range reached: %.2f m (the sensor's beyond-cut samples reach %.2f m)\n", max_range_m,
                         reference_max_depth_m);
  for (const RangeEvalBand& band : bands) {
    out << absl::StrFormat(
        "  %.1f-%.1f m: %d seen vertices, signed median %+.2f cm, |error| median %.2f cm, p90 %.2f cm; completeness "
        "%.1f %% of %d samples\n",
        band.from_m, band.to_m, band.seen, 100 * band.error_signed_median_m, 100 * band.error_abs_median_m,
        100 * band.error_abs_p90_m, 100 * band.completeness_5cm, band.reference_samples);
  }
  return out.str();
}

std::vector<RangeEvalFrame> SelectRangeEvalFrames(const std::vector<double>& color_timestamps,
                                                  const std::vector<StampedPose>& world_from_depth, int max_frames,
                                                  double max_dt) {
  std::vector<RangeEvalFrame> posed;
  if (world_from_depth.empty()) return posed;
  std::vector<StampedPose> poses = world_from_depth;
  std::sort(poses.begin(), poses.end(),
            [](const StampedPose& a, const StampedPose& b) { return a.timestamp < b.timestamp; });
  for (size_t i = 0; i < color_timestamps.size(); ++i) {
    const double t = color_timestamps[i];
    auto it = std::lower_bound(poses.begin(), poses.end(), t,
                               [](const StampedPose& p, double time) { return p.timestamp < time; });
    const StampedPose* best = nullptr;
    if (it != poses.end()) best = &*it;
    if (it != poses.begin() && (best == nullptr || t - std::prev(it)->timestamp < best->timestamp - t)) {
      best = &*std::prev(it);
    }
    if (best != nullptr && std::abs(best->timestamp - t) <= max_dt) posed.push_back({i, best->world_from_camera});
  }
  if (posed.size() <= static_cast<size_t>(max_frames)) return posed;
  std::vector<RangeEvalFrame> chosen;
  for (int k = 0; k < max_frames; ++k) {
    // Evenly spread, first and last included.
    const size_t at =
        max_frames == 1
            ? 0
            : static_cast<size_t>(std::llround(static_cast<double>(k) * (posed.size() - 1) / (max_frames - 1)));
    chosen.push_back(posed[at]);
  }
  return chosen;
}

absl::StatusOr<RangeEvalResult> EvaluateRangeExtension(const TriangleMesh& enhanced, const TriangleMesh& depth_only,
                                                       const RgbdCalibration& calibration,
                                                       const std::vector<RangeEvalFrame>& frames,
                                                       const RangeEvalLoader& load, const RangeEvalOptions& options) {
  std::string why;
  if (!options.Check(&why)) return absl::InvalidArgumentError("RangeEvalOptions: " + why);
  if (frames.empty()) return absl::InvalidArgumentError("no frame of the dataset is posed by the trajectory");
  RangeEvalResult result;
  result.beyond_m = options.beyond_m;
  result.frames_used = static_cast<int>(frames.size());

  // The extra vertices: no depth-only vertex within the tolerance.
  std::vector<uint32_t> extra;
  {
    const PointGrid shared(depth_only.positions, static_cast<float>(std::max(0.01, options.match_tolerance_m)));
    for (size_t v = 0; v < enhanced.positions.size(); ++v) {
      if (shared.Nearest(enhanced.positions[v]).second > options.match_tolerance_m) {
        extra.push_back(static_cast<uint32_t>(v));
      }
    }
  }
  result.extra_vertices = extra.size();

  const PinholeCamera& distorted = calibration.depth;
  const PinholeCamera camera = distorted.WithoutDistortion();
  cv::Mat map_x, map_y;
  if (distorted.HasDistortion()) {
    const cv::Matx33d k(distorted.fx, 0, distorted.cx, 0, distorted.fy, distorted.cy, 0, 0, 1);
    cv::initUndistortRectifyMap(k, std::vector<double>(distorted.distortion.begin(), distorted.distortion.end()),
                                cv::noArray(), k, cv::Size(distorted.width, distorted.height), CV_32FC1, map_x, map_y);
  }
  const MeshDistance to_enhanced(enhanced);
  const MeshDistance to_depth_only(depth_only);
  const int cell = options.zbuffer_cell_px;
  const int grid_w = (camera.width + cell - 1) / cell;
  const int grid_h = (camera.height + cell - 1) / cell;

  // One frame: the enhanced mesh's z-buffer, the extra vertices' errors, the completeness samples.
  auto evaluate_frame = [&](uint32_t f, Partial* out) -> absl::Status {
    ASSIGN_OR_RETURN(const RgbdFrame frame, load(frames[f].index));
    if (frame.depth.cols != distorted.width || frame.depth.rows != distorted.height || frame.depth.type() != CV_16UC1) {
      return absl::InvalidArgumentError(absl::StrCat("frame ", frames[f].index, ": depth is not ", distorted.width, "x",
                                                     distorted.height, " 16-bit"));
    }
    const cv::Mat depth = MetricDepth(frame, calibration, map_x, map_y);
    const Rigid3d depth_from_world = frames[f].world_from_depth.inverse();
    const Eigen::Matrix3f rotation = depth_from_world.rotation().cast<float>();
    const Eigen::Vector3f translation = depth_from_world.translation().cast<float>();
    auto project = [&](const Eigen::Vector3f& world, Eigen::Vector3f* in_camera, int* u, int* v) {
      *in_camera = rotation * world + translation;
      if (in_camera->z() < 0.05f) return false;
      const double x = camera.fx * in_camera->x() / in_camera->z() + camera.cx;
      const double y = camera.fy * in_camera->y() / in_camera->z() + camera.cy;
      *u = static_cast<int>(std::lround(x));
      *v = static_cast<int>(std::lround(y));
      return *u >= 0 && *v >= 0 && *u < camera.width && *v < camera.height;
    };
    // The enhanced mesh's z-buffer on cells of zbuffer_cell_px: its triangles rasterised with their
    // nearest vertex's depth (vertex splats alone leave gaps where the mesh is sparser than the
    // cells, and the surfaces behind would show through them).
    std::vector<float> zbuffer(static_cast<size_t>(grid_w) * grid_h, std::numeric_limits<float>::infinity());
    std::vector<Eigen::Vector3f> projected(enhanced.positions.size());  // cell x, cell y, z (z <= 0: behind)
    for (size_t k = 0; k < enhanced.positions.size(); ++k) {
      const Eigen::Vector3f c = rotation * enhanced.positions[k] + translation;
      projected[k] = c.z() < 0.05f
                         ? Eigen::Vector3f(0, 0, -1)
                         : Eigen::Vector3f(static_cast<float>((camera.fx * c.x() / c.z() + camera.cx) / cell),
                                           static_cast<float>((camera.fy * c.y() / c.z() + camera.cy) / cell), c.z());
    }
    constexpr int kMaxTriangleCells = 4096;  // larger projections (a triangle at the lens) are skipped
    for (const auto& triangle : enhanced.triangles) {
      const Eigen::Vector3f& a = projected[triangle[0]];
      const Eigen::Vector3f& b = projected[triangle[1]];
      const Eigen::Vector3f& c = projected[triangle[2]];
      if (a.z() <= 0 || b.z() <= 0 || c.z() <= 0) continue;
      const int x0 = std::max(0, static_cast<int>(std::floor(std::min({a.x(), b.x(), c.x()}))));
      const int x1 = std::min(grid_w - 1, static_cast<int>(std::floor(std::max({a.x(), b.x(), c.x()}))));
      const int y0 = std::max(0, static_cast<int>(std::floor(std::min({a.y(), b.y(), c.y()}))));
      const int y1 = std::min(grid_h - 1, static_cast<int>(std::floor(std::max({a.y(), b.y(), c.y()}))));
      if (x0 > x1 || y0 > y1 || (x1 - x0 + 1) * (y1 - y0 + 1) > kMaxTriangleCells) continue;
      const float z = std::min({a.z(), b.z(), c.z()});
      const float area = (b.x() - a.x()) * (c.y() - a.y()) - (b.y() - a.y()) * (c.x() - a.x());
      for (int y = y0; y <= y1; ++y) {
        for (int x = x0; x <= x1; ++x) {
          bool inside = x1 == x0 && y1 == y0;  // a triangle within one cell covers it
          if (!inside && area != 0.0f) {
            // The cell's centre against the three edges (either winding).
            const float px = x + 0.5f, py = y + 0.5f;
            const float w0 = (b.x() - a.x()) * (py - a.y()) - (b.y() - a.y()) * (px - a.x());
            const float w1 = (c.x() - b.x()) * (py - b.y()) - (c.y() - b.y()) * (px - b.x());
            const float w2 = (a.x() - c.x()) * (py - c.y()) - (a.y() - c.y()) * (px - c.x());
            inside = area > 0 ? (w0 >= 0 && w1 >= 0 && w2 >= 0) : (w0 <= 0 && w1 <= 0 && w2 <= 0);
          }
          if (!inside) continue;
          float& nearest = zbuffer[static_cast<size_t>(y) * grid_w + x];
          nearest = std::min(nearest, z);
        }
      }
    }
    Eigen::Vector3f p;
    int u = 0, v = 0;
    for (const Eigen::Vector3f& vertex : enhanced.positions) {  // points and slivers no cell centre is in
      if (!project(vertex, &p, &u, &v)) continue;
      float& z = zbuffer[static_cast<size_t>(v / cell) * grid_w + u / cell];
      z = std::min(z, p.z());
    }
    for (uint32_t e : extra) {
      if (!project(enhanced.positions[e], &p, &u, &v)) continue;
      const float nearest = zbuffer[static_cast<size_t>(v / cell) * grid_w + u / cell];
      const double sigma = options.noise_coefficient * p.z() * p.z();
      if (p.z() > nearest + options.visibility_tolerance_m + 3.0 * sigma) continue;  // hidden here
      const float sensor = depth.at<float>(v, u);
      if (!(sensor > options.beyond_m) || sensor > options.sensor_depth_max_m) continue;
      const float ray_length = std::sqrt(1.0f + (p.x() * p.x() + p.y() * p.y()) / (p.z() * p.z()));
      out->observations.push_back({e, f, (p.z() - sensor) * ray_length, sensor});
    }
    for (int y = options.pixel_stride / 2; y < depth.rows; y += options.pixel_stride) {
      for (int x = options.pixel_stride / 2; x < depth.cols; x += options.pixel_stride) {
        const float z = depth.at<float>(y, x);
        if (!(z > options.beyond_m) || z > options.sensor_depth_max_m) continue;
        const Eigen::Vector3d in_camera = camera.Unproject(Eigen::Vector2d(x, y), z);
        const Eigen::Vector3f world = (frames[f].world_from_depth * in_camera).cast<float>();
        ++out->reference_samples;
        out->reference_depths.push_back(z);
        if (to_enhanced.Distance(world) <= options.completeness_radius_m) {
          ++out->hits_enhanced;
          out->hit_depths.push_back(z);
        }
        if (to_depth_only.Distance(world) <= options.completeness_radius_m) ++out->hits_depth_only;
      }
    }
    return absl::OkStatus();
  };

  const unsigned hardware = std::max(1u, std::thread::hardware_concurrency());
  const size_t workers =
      std::min<size_t>(frames.size(), options.threads > 0 ? static_cast<size_t>(options.threads) : hardware);
  std::vector<Partial> partials(workers);
  {
    std::vector<std::thread> pool;
    for (size_t w = 0; w < workers; ++w) {
      pool.emplace_back([&, w] {
        for (size_t f = w; f < frames.size() && partials[w].status.ok(); f += workers) {
          partials[w].status = evaluate_frame(static_cast<uint32_t>(f), &partials[w]);
        }
      });
    }
    for (std::thread& t : pool) t.join();
  }
  std::vector<Observation> observations;
  std::vector<float> hit_depths, reference_depths;
  size_t hits_enhanced = 0, hits_depth_only = 0;
  for (Partial& partial : partials) {
    RETURN_IF_ERROR(partial.status);
    observations.insert(observations.end(), partial.observations.begin(), partial.observations.end());
    hit_depths.insert(hit_depths.end(), partial.hit_depths.begin(), partial.hit_depths.end());
    reference_depths.insert(reference_depths.end(), partial.reference_depths.begin(), partial.reference_depths.end());
    result.reference_samples += partial.reference_samples;
    hits_enhanced += partial.hits_enhanced;
    hits_depth_only += partial.hits_depth_only;
  }

  // Per seen vertex: the median over (at most max_observations of) its frames, in frame order.
  std::sort(observations.begin(), observations.end(), [](const Observation& a, const Observation& b) {
    return a.vertex != b.vertex ? a.vertex < b.vertex : a.frame < b.frame;
  });
  std::vector<double> signed_errors, abs_errors, rel_signed, rel_abs, sensor_depths;
  size_t within = 0;
  for (size_t begin = 0; begin < observations.size();) {
    size_t end = begin;
    while (end < observations.size() && observations[end].vertex == observations[begin].vertex) ++end;
    const size_t used = std::min<size_t>(end - begin, static_cast<size_t>(options.max_observations));
    std::vector<double> errors, depths;
    for (size_t k = begin; k < begin + used; ++k) {
      errors.push_back(observations[k].error);
      depths.push_back(observations[k].sensor_depth);
    }
    const double error = Quantile(errors, 0.5);
    const double sensor = Quantile(depths, 0.5);
    signed_errors.push_back(error);
    abs_errors.push_back(std::abs(error));
    rel_signed.push_back(error / sensor);
    rel_abs.push_back(std::abs(error) / sensor);
    sensor_depths.push_back(sensor);
    if (std::abs(error) <= 3.0 * options.noise_coefficient * sensor * sensor) ++within;
    begin = end;
  }
  result.seen_beyond_cut = signed_errors.size();
  result.error_signed_median_m = Quantile(signed_errors, 0.5);
  result.error_abs_median_m = Quantile(abs_errors, 0.5);
  result.error_abs_p90_m = Quantile(abs_errors, 0.9);
  result.error_rel_signed_median = Quantile(rel_signed, 0.5);
  result.error_rel_abs_median = Quantile(rel_abs, 0.5);
  result.within_3_sigma = signed_errors.empty() ? 0.0 : static_cast<double>(within) / signed_errors.size();
  if (result.reference_samples > 0) {
    result.completeness_5cm = static_cast<double>(hits_enhanced) / result.reference_samples;
    result.completeness_depth_only_5cm = static_cast<double>(hits_depth_only) / result.reference_samples;
  }
  result.max_range_m = QuantileF(hit_depths, 0.99);
  result.reference_max_depth_m = QuantileF(reference_depths, 0.99);

  // The same by band of sensor depth.
  struct BandSums {
    std::vector<double> signed_errors, abs_errors;
    size_t samples = 0, hits = 0;
  };
  std::vector<BandSums> sums;
  const auto band_at = [&](double z) -> BandSums& {
    const auto band = static_cast<size_t>(std::max(0.0, std::floor((z - options.beyond_m) / options.band_width_m)));
    if (band >= sums.size()) sums.resize(band + 1);
    return sums[band];
  };
  for (size_t k = 0; k < signed_errors.size(); ++k) {
    BandSums& band = band_at(sensor_depths[k]);
    band.signed_errors.push_back(signed_errors[k]);
    band.abs_errors.push_back(abs_errors[k]);
  }
  for (const float z : reference_depths) ++band_at(z).samples;
  for (const float z : hit_depths) ++band_at(z).hits;
  for (size_t k = 0; k < sums.size(); ++k) {
    const BandSums& band = sums[k];
    if (band.signed_errors.empty() && band.samples == 0) continue;
    RangeEvalBand out;
    out.from_m = options.beyond_m + options.band_width_m * static_cast<double>(k);
    out.to_m = out.from_m + options.band_width_m;
    out.seen = band.signed_errors.size();
    out.error_signed_median_m = Quantile(band.signed_errors, 0.5);
    out.error_abs_median_m = Quantile(band.abs_errors, 0.5);
    out.error_abs_p90_m = Quantile(band.abs_errors, 0.9);
    out.reference_samples = band.samples;
    if (band.samples > 0) out.completeness_5cm = static_cast<double>(band.hits) / band.samples;
    result.bands.push_back(out);
  }
  return result;
}

absl::StatusOr<RangeEvalResult> EvaluateJobOutput(const std::string& out_dir, const std::string& dataset_path,
                                                  const DatasetOptions& dataset_options, RangeEvalOptions options) {
  const fs::path out(out_dir);
  if (options.beyond_m <= 0.0) {
    std::ifstream in(out / "report.json");
    if (!in) return absl::NotFoundError(absl::StrCat("no report.json in ", out_dir, " (give --beyond)"));
    const nlohmann::json report = nlohmann::json::parse(in, nullptr, /*allow_exceptions=*/false);
    if (!report.is_object() || !report.contains("options") || !report["options"].is_object() ||
        !report["options"].contains("depth_max") || !report["options"]["depth_max"].is_number()) {
      return absl::InvalidArgumentError(
          absl::StrCat((out / "report.json").string(), " has no options.depth_max (give --beyond)"));
    }
    options.beyond_m = report["options"]["depth_max"].get<double>();
  }
  std::error_code no_throw;  // a path the filesystem rejects reads as "no PLY": the Draco read reports it
  const bool have_ply = fs::exists(out / "mesh.ply", no_throw);
  ASSIGN_OR_RETURN(const TriangleMesh enhanced,
                   have_ply ? ReadPly((out / "mesh.ply").string()) : ReadDraco((out / "mesh.drc").string()));
  ASSIGN_OR_RETURN(const TriangleMesh depth_only, ReadDraco((out / "mesh_depth_only.drc").string()));
  ASSIGN_OR_RETURN(const std::vector<StampedPose> trajectory, ReadTumTrajectory((out / "trajectory.txt").string()));
  ASSIGN_OR_RETURN(const Dataset dataset, Dataset::Open(dataset_path, dataset_options));
  std::vector<double> stamps;
  stamps.reserve(dataset.size());
  for (const FrameRecord& record : dataset.records()) stamps.push_back(record.color_timestamp);
  const std::vector<RangeEvalFrame> frames =
      SelectRangeEvalFrames(stamps, trajectory, options.max_frames, options.max_association_dt);
  return EvaluateRangeExtension(
      enhanced, depth_only, dataset.calibration(), frames, [&dataset](size_t i) { return dataset.LoadFrame(i); },
      options);
}

}  // namespace rgbd

// `rgbd calibrate --images GLOB [--images2 GLOB] --board COLSxROWS --square METRES --out FILE [--json]`
// (docs/CONTRACT.md, docs/calibration.md): checkerboard calibration of one camera, or of two
// cameras and their relative pose (paper §3.2), written as a calibration file that
// ReadCalibration (common/dataset/calibration_io.h) accepts. With two cameras the first (--images)
// is the colour camera and the second (--images2) the depth (IR) camera.
#include <glob.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Geometry>
#include <nlohmann/json.hpp>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "client/cli/commands.h"
#include "common/dataset/calibration_io.h"
#include "worker/calibration/affine_correction.h"
#include "worker/calibration/camera_calibration.h"
#include "worker/calibration/checkerboard.h"

namespace rgbd::cli {
namespace {

using calibration::CameraCalibrationResult;

// Expands a glob(3) pattern (the shell may have passed it quoted); sorted matches.
absl::StatusOr<std::vector<std::string>> ExpandGlob(const std::string& pattern) {
  glob_t matches{};
  const int code = ::glob(pattern.c_str(), GLOB_TILDE, nullptr, &matches);
  std::vector<std::string> paths;
  if (code == 0) {
    for (size_t i = 0; i < matches.gl_pathc; ++i) paths.emplace_back(matches.gl_pathv[i]);
  }
  ::globfree(&matches);
  if (code != 0 && code != GLOB_NOMATCH) return absl::InternalError(absl::StrCat("cannot expand '", pattern, "'"));
  if (paths.empty()) return absl::NotFoundError(absl::StrCat("no images match '", pattern, "'"));
  std::sort(paths.begin(), paths.end());
  return paths;
}

// NaN (no covariance) becomes null in JSON.
nlohmann::json Number(double value) { return std::isfinite(value) ? nlohmann::json(value) : nlohmann::json(); }

nlohmann::json CameraJson(const CameraCalibrationResult& result, const calibration::ImageSetCorners& images) {
  const PinholeCamera& c = result.camera;
  const auto& s = result.std_dev;
  nlohmann::json json;
  json["rms_px"] = result.rms_px;
  json["width"] = c.width;
  json["height"] = c.height;
  json["fx"] = c.fx;
  json["fy"] = c.fy;
  json["cx"] = c.cx;
  json["cy"] = c.cy;
  json["dist"] = {c.distortion[0], c.distortion[1], c.distortion[2], c.distortion[3], c.distortion[4]};
  json["std"] = {{"fx", Number(s[calibration::kFx])},
                 {"fy", Number(s[calibration::kFy])},
                 {"cx", Number(s[calibration::kCx])},
                 {"cy", Number(s[calibration::kCy])},
                 {"dist", {Number(s[calibration::kK1]), Number(s[calibration::kK2]), Number(s[calibration::kP1]),
                           Number(s[calibration::kP2]), Number(s[calibration::kK3])}}};
  json["sigma_px"] = result.sigma_px;
  json["initial"] = {{"fx", result.initial.fx}, {"fy", result.initial.fy}, {"cx", result.initial.cx},
                     {"cy", result.initial.cy}, {"rms_px", result.initial_rms_px}};
  json["views"] = {{"images", images.paths.size()}, {"used", result.views.size()}, {"skipped", images.skipped}};
  json["corners"] = result.num_corners;
  json["iterations"] = result.iterations;
  return json;
}

// Table 2 of the paper: value +- standard deviation for every parameter of a camera.
std::string CameraText(const std::string& title, const CameraCalibrationResult& r,
                       const calibration::ImageSetCorners& images) {
  std::string text = absl::StrFormat("%s: %d of %d images used, %d corners, rms %.4f px\n", title,
                                     static_cast<int>(r.views.size()), static_cast<int>(images.paths.size()),
                                     r.num_corners, r.rms_px);
  for (const std::string& skipped : images.skipped) absl::StrAppend(&text, "  skipped (no board): ", skipped, "\n");
  const PinholeCamera& c = r.camera;
  const double values[calibration::kNumCameraParameters] = {
      c.fx, c.fy, c.cx, c.cy, c.distortion[0], c.distortion[1], c.distortion[2], c.distortion[3], c.distortion[4]};
  for (int i = 0; i < calibration::kNumCameraParameters; ++i) {
    absl::StrAppendFormat(&text, "  %-2s %14.6f +- %.6f\n", calibration::CameraParameterName(i), values[i], r.std_dev[i]);
  }
  return text;
}

std::vector<double> StdList(const CameraCalibrationResult& r) { return {r.std_dev.begin(), r.std_dev.end()}; }

struct Args {
  std::string images, images2, board, out;
  double square = 0.0;
  bool json = false;
  bool no_k3 = false;
  bool no_tangential = false;
  int threads = 1;
};

int Run(const Args& args) {
  const auto fail = [](const absl::Status& status) {
    std::cerr << "rgbd calibrate: " << status.message() << "\n";
    return 1;
  };
  const auto board = calibration::ParseBoardSize(args.board, args.square);
  if (!board.ok()) {
    std::cerr << "rgbd calibrate: " << board.status().message() << "\n";
    return 2;
  }
  calibration::CalibrationOptions options;
  options.estimate_k3 = !args.no_k3;
  options.estimate_tangential = !args.no_tangential;
  options.num_threads = std::max(1, args.threads);

  const auto paths = ExpandGlob(args.images);
  if (!paths.ok()) return fail(paths.status());
  const auto first = calibration::DetectCornersInImages(*paths, *board);
  if (!first.ok()) return fail(first.status());

  RgbdCalibration file;
  std::vector<CalibrationExtraKey> extra = {
      {"board", {static_cast<double>(board->cols), static_cast<double>(board->rows), board->square_size}}};
  nlohmann::json json;
  std::string text;

  if (args.images2.empty()) {
    if (first->NumFound() < options.min_views) {
      return fail(absl::FailedPreconditionError(absl::StrCat("the board was found in ", first->NumFound(), " of ",
                                                             first->paths.size(), " images; at least ",
                                                             options.min_views, " are needed")));
    }
    const auto result = calibration::CalibrateCamera(*board, first->views, first->width, first->height, options);
    if (!result.ok()) return fail(result.status());
    file.color = file.depth = result->camera;
    file.color_from_depth = Rigid3d::Identity();
    file.depth_registered_to_color = true;
    extra.push_back({"color_rms_px", {result->rms_px}});
    extra.push_back({"color_std", StdList(*result)});
    json = CameraJson(*result, *first);
    text = CameraText("camera", *result, *first);
  } else {
    const auto paths2 = ExpandGlob(args.images2);
    if (!paths2.ok()) return fail(paths2.status());
    if (paths2->size() != paths->size()) {
      return fail(absl::InvalidArgumentError(absl::StrCat("--images matches ", paths->size(), " files, --images2 ",
                                                          paths2->size(), "; they must pair up (sorted by name)")));
    }
    const auto second = calibration::DetectCornersInImages(*paths2, *board);
    if (!second.ok()) return fail(second.status());
    for (const auto* set : {&*first, &*second}) {
      if (set->NumFound() < options.min_views) {
        return fail(absl::FailedPreconditionError(absl::StrCat("the board was found in ", set->NumFound(), " of ",
                                                               set->paths.size(), " images of a camera; at least ",
                                                               options.min_views, " are needed")));
      }
    }
    const auto result = calibration::CalibrateStereo(*board, first->views, first->width, first->height, second->views,
                                                     second->width, second->height, options);
    if (!result.ok()) return fail(result.status());
    // First camera = colour, second = depth (IR): first_from_second = color_from_depth.
    file.color = result->first.camera;
    file.depth = result->second.camera;
    file.color_from_depth = result->first_from_second;
    file.depth_registered_to_color = false;
    // §3.3.1: affine depth-to-colour pixel correction from the corners both images show.
    std::vector<Eigen::Vector2d> depth_pixels, color_pixels;
    for (size_t i = 0; i < first->views.size(); ++i) {
      if (first->views[i].empty() || second->views[i].empty()) continue;
      depth_pixels.insert(depth_pixels.end(), second->views[i].begin(), second->views[i].end());
      color_pixels.insert(color_pixels.end(), first->views[i].begin(), first->views[i].end());
    }
    const auto affine = calibration::FitDepthToColorAffine(depth_pixels, color_pixels);
    if (affine.ok()) file.depth_to_color_affine = affine->affine;

    const std::array<double, 6>& pose_std = result->relative_pose_std_dev;
    extra.push_back({"color_rms_px", {result->first.rms_px}});
    extra.push_back({"color_std", StdList(result->first)});
    extra.push_back({"depth_rms_px", {result->second.rms_px}});
    extra.push_back({"depth_std", StdList(result->second)});
    extra.push_back({"stereo_rms_px", {result->rms_px}});
    extra.push_back({"color_from_depth_std", {pose_std.begin(), pose_std.end()}});
    if (affine.ok()) extra.push_back({"depth_to_color_affine_rms_px", {affine->rms_px}});

    json = CameraJson(result->first, *first);
    json["camera"] = "color";
    json["camera2"] = CameraJson(result->second, *second);
    json["camera2"]["camera"] = "depth";
    const Rigid3d& pose = result->first_from_second;
    const Eigen::AngleAxisd angle_axis(pose.linear());
    const Eigen::Vector3d rotation_vector = angle_axis.angle() * angle_axis.axis();
    Eigen::Matrix<double, 3, 3, Eigen::RowMajor> rotation = pose.linear();
    nlohmann::json relative;
    relative["name"] = "color_from_depth";
    relative["rotation"] = std::vector<double>(rotation.data(), rotation.data() + 9);
    relative["translation"] = {pose.translation().x(), pose.translation().y(), pose.translation().z()};
    relative["rotation_vector"] = {rotation_vector.x(), rotation_vector.y(), rotation_vector.z()};
    relative["angle_deg"] = angle_axis.angle() * 180.0 / M_PI;
    relative["baseline"] = pose.translation().norm();
    relative["std"] = {{"rotation_vector", {Number(pose_std[0]), Number(pose_std[1]), Number(pose_std[2])}},
                       {"translation", {Number(pose_std[3]), Number(pose_std[4]), Number(pose_std[5])}}};
    relative["rms_px"] = result->rms_px;
    relative["common_views"] = result->num_common_views;
    json["relative_pose"] = relative;
    json["stereo_rms_px"] = result->rms_px;
    if (affine.ok()) {
      json["depth_to_color_affine"] = {{"affine", affine->affine}, {"rms_px", affine->rms_px},
                                       {"points", affine->num_points}};
    }

    text = CameraText("color camera (--images)", result->first, *first) +
           CameraText("depth camera (--images2)", result->second, *second);
    absl::StrAppendFormat(&text, "color_from_depth: %d common views, rms %.4f px over both cameras\n",
                          result->num_common_views, result->rms_px);
    const char* names[6] = {"rx", "ry", "rz", "tx", "ty", "tz"};
    const double values[6] = {rotation_vector.x(),    rotation_vector.y(),    rotation_vector.z(),
                              pose.translation().x(), pose.translation().y(), pose.translation().z()};
    for (int i = 0; i < 6; ++i) absl::StrAppendFormat(&text, "  %s %14.6f +- %.6f\n", names[i], values[i], pose_std[i]);
    absl::StrAppendFormat(&text, "  rotation %.4f deg, baseline %.6f (square units)\n", angle_axis.angle() * 180.0 / M_PI,
                          pose.translation().norm());
    if (affine.ok()) {
      absl::StrAppendFormat(&text, "depth_to_color_affine: [%.5f %.5f %.3f; %.5f %.5f %.3f], rms %.3f px over %d corners\n",
                            affine->affine[0], affine->affine[1], affine->affine[2], affine->affine[3], affine->affine[4],
                            affine->affine[5], affine->rms_px, affine->num_points);
    }
  }

  // Check the folder first: OpenCV would log its own error line before failing.
  const std::filesystem::path parent = std::filesystem::path(args.out).parent_path();
  if (!parent.empty() && !std::filesystem::is_directory(parent)) {
    return fail(absl::NotFoundError(absl::StrCat("output folder does not exist: ", parent.string())));
  }
  const absl::Status written = WriteCalibration(args.out, file, extra);
  if (!written.ok()) return fail(written);
  json["out"] = args.out;
  if (args.json) {
    std::cout << json.dump() << "\n";
  } else {
    std::cout << text << "wrote " << args.out << "\n";
  }
  return 0;
}

}  // namespace

void RegisterCalibrate(CLI::App& app) {
  auto args = std::make_shared<Args>();
  CLI::App* cmd = app.add_subcommand(
      "calibrate",
      "Calibrate one camera (or two, with --images2, and their relative pose) from checkerboard images: intrinsics, "
      "distortion k1 k2 p1 p2 k3 and standard deviations (paper §3.2); writes a calibration file");
  cmd->add_option("--images", args->images, "Glob of the (colour) camera's checkerboard images, e.g. 'left*.jpg'")
      ->required();
  cmd->add_option("--images2", args->images2,
                  "Glob of the second (depth/IR) camera's images of the same scenes, paired with --images by sorted name");
  cmd->add_option("--board", args->board, "Inner corners COLSxROWS, e.g. 9x6")->required();
  cmd->add_option("--square", args->square, "Square size in metres (translations come out in its unit)")->required();
  cmd->add_option("--out", args->out, "Calibration file to write (.yaml/.yml or .json)")->required();
  cmd->add_flag("--json", args->json, "Print one JSON object: {rms_px, fx, fy, cx, cy, dist, std, ...}");
  cmd->add_flag("--no-k3", args->no_k3, "Hold k3 at zero");
  cmd->add_flag("--no-tangential", args->no_tangential, "Hold p1, p2 at zero");
  cmd->add_option("--threads", args->threads, "Solver threads (default 1)");
  cmd->callback([args] { ExitCode() = Run(*args); });
}

}  // namespace rgbd::cli

#include "common/dataset/dataset.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <regex>
#include <sstream>

#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "common/dataset/associate.h"
#include "common/dataset/calibration_io.h"
#include "common/dataset/image_file.h"
#include "common/dataset/trajectory_io.h"
#include "common/geometry/calibration_check.h"
#include "common/util/status_macros.h"

namespace rgbd {
namespace fs = std::filesystem;
namespace {

struct StampedFile {
  double timestamp;
  std::string path;
};

// The filesystem queries of a dataset reader never throw: the paths come from the user's index
// files, and a name past NAME_MAX (ENAMETOOLONG) or a folder it may not read (EACCES) made the
// throwing overloads abort `rgbd upload` (found by server/fuzz/dataset_lists_fuzzer). Such a path
// counts as missing.
bool PathExists(const fs::path& path) {
  std::error_code ec;
  return fs::exists(path, ec);
}
bool IsDirectory(const fs::path& path) {
  std::error_code ec;
  return fs::is_directory(path, ec);
}
// The entries of a folder; empty when it cannot be listed.
std::vector<fs::path> FolderEntries(const fs::path& dir, bool regular_files_only) {
  std::vector<fs::path> entries;
  std::error_code ec;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    std::error_code type_ec;
    if (regular_files_only && !it->is_regular_file(type_ec)) continue;
    entries.push_back(it->path());
  }
  return entries;
}

// Reads a TUM index file (`timestamp filename` per line, `#` comments).
absl::StatusOr<std::vector<StampedFile>> ReadTumIndex(const fs::path& dir, const std::string& name) {
  const fs::path index = dir / name;
  std::ifstream in(index);
  if (!in) return absl::NotFoundError(absl::StrCat("missing index file: ", index.string()));
  std::vector<StampedFile> files;
  std::string line;
  int line_number = 0;
  while (std::getline(in, line)) {
    ++line_number;
    const size_t first = line.find_first_not_of(" \t\r");
    if (first == std::string::npos || line[first] == '#') continue;
    std::istringstream fields(line);
    StampedFile file;
    std::string relative;
    if (!(fields >> file.timestamp >> relative)) {
      return absl::InvalidArgumentError(
          absl::StrCat(index.string(), ":", line_number, ": expected 'timestamp filename'"));
    }
    file.path = (dir / relative).string();
    files.push_back(std::move(file));
  }
  std::sort(files.begin(), files.end(),
            [](const StampedFile& a, const StampedFile& b) { return a.timestamp < b.timestamp; });
  return files;
}

// Pairs every colour image with the nearest depth image in time (associate.h), sorted by colour time.
std::vector<FrameRecord> AssociateByTimestamp(const std::vector<StampedFile>& colors,
                                              const std::vector<StampedFile>& depths, double max_dt) {
  std::vector<double> color_times, depth_times;
  for (const StampedFile& file : colors) color_times.push_back(file.timestamp);
  for (const StampedFile& file : depths) depth_times.push_back(file.timestamp);
  std::vector<FrameRecord> records;
  for (const TimestampMatch& match : AssociateTimestamps(color_times, depth_times, max_dt)) {
    records.push_back({colors[match.first].timestamp,
                       depths[match.second].timestamp,
                       colors[match.first].path,
                       depths[match.second].path,
                       {}});
  }
  return records;
}

std::vector<std::string> ListFiles(const fs::path& dir, const std::vector<std::string>& extensions) {
  std::vector<std::string> files;
  for (const fs::path& entry : FolderEntries(dir, /*regular_files_only=*/true)) {
    const std::string ext = absl::AsciiStrToLower(entry.extension().string());
    if (std::find(extensions.begin(), extensions.end(), ext) != extensions.end()) files.push_back(entry.string());
  }
  std::sort(files.begin(), files.end());
  return files;
}

RgbdCalibration CalibrationFromIntrinsics(double fx, double fy, double cx, double cy, int width,
                                          int height, double units_per_metre) {
  RgbdCalibration calibration;
  calibration.color.width = width;
  calibration.color.height = height;
  calibration.color.fx = fx;
  calibration.color.fy = fy;
  calibration.color.cx = cx;
  calibration.color.cy = cy;
  calibration.depth = calibration.color;
  calibration.depth_units_per_metre = units_per_metre;
  calibration.depth_registered_to_color = true;
  return calibration;
}

// Intrinsics a pipeline can use, by the server's own rule (CheckCalibration: image sizes it
// accepts, finite positive focal lengths, the principal point inside the image, ...). A dataset
// file with other values is treated like a
// malformed one (the layout's defaults apply), never passed on: fx = 0 would divide by zero in
// every back-projection (found by common/dataset/fuzz/dataset_layouts_fuzzer).
std::optional<RgbdCalibration> UsableOrNothing(const RgbdCalibration& calibration) {
  if (!CheckCalibration(calibration).ok()) return std::nullopt;
  return calibration;
}

// Open3D's camera_intrinsic.json: {"width", "height", "intrinsic_matrix": [9, column-major]}.
std::optional<RgbdCalibration> ReadOpen3dIntrinsics(const fs::path& file) {
  if (!PathExists(file)) return std::nullopt;
  cv::FileStorage storage;
  std::vector<double> k;
  int width = 0, height = 0;
  try {
    if (!storage.open(file.string(), cv::FileStorage::READ | cv::FileStorage::FORMAT_JSON)) return std::nullopt;
    // Reading nodes of the wrong type throws too, not only opening a malformed file.
    storage["intrinsic_matrix"] >> k;
    width = static_cast<int>(storage["width"]);
    height = static_cast<int>(storage["height"]);
  } catch (const cv::Exception&) {
    return std::nullopt;
  }
  if (k.size() != 9) return std::nullopt;
  return UsableOrNothing(CalibrationFromIntrinsics(k[0], k[4], k[6], k[7], width, height, 1000.0));
}

// 7-Scenes camera-intrinsics.txt: a 3x3 matrix as text.
std::optional<RgbdCalibration> ReadMatrixIntrinsics(const fs::path& file) {
  std::ifstream in(file);
  if (!in) return std::nullopt;
  double k[9];
  for (double& value : k) {
    if (!(in >> value)) return std::nullopt;
  }
  return UsableOrNothing(CalibrationFromIntrinsics(k[0], k[4], k[2], k[5], 640, 480, 1000.0));
}

// The numbers of a text file, separated by white space or commas (CSV), skipping lines that
// start with '#'; nullopt when it is missing or holds anything that is not a number.
std::optional<std::vector<double>> ReadNumbersSkippingComments(const fs::path& file) {
  std::ifstream in(file);
  if (!in) return std::nullopt;
  std::vector<double> values;
  std::string line;
  while (std::getline(in, line)) {
    const absl::string_view trimmed = absl::StripLeadingAsciiWhitespace(line);
    if (trimmed.empty() || trimmed.front() == '#') continue;
    std::string text(trimmed);
    std::replace(text.begin(), text.end(), ',', ' ');
    std::istringstream words{text};
    double value = 0.0;
    while (words >> value) values.push_back(value);
    if (!words.eof()) return std::nullopt;
  }
  return values;
}

// One camera of a two-camera rig as text: the 3x3 K, then optionally its distortion (OpenCV's
// order, up to k1..k6 of the rational model). Its pixel size comes from its first image's header.
std::optional<PinholeCamera> ReadCameraMatrixFile(const fs::path& file, const std::string& first_image) {
  const auto values = ReadNumbersSkippingComments(file);
  if (!values || values->size() < 9 || values->size() > 9 + kDistortionCoefficients) return std::nullopt;
  const std::optional<cv::Size> size = ImageFileSize(first_image);
  if (!size) return std::nullopt;
  PinholeCamera camera;
  camera.width = size->width;
  camera.height = size->height;
  const std::vector<double>& k = *values;
  camera.fx = k[0];
  camera.fy = k[4];
  camera.cx = k[2];
  camera.cy = k[5];
  for (size_t i = 9; i < k.size(); ++i) camera.distortion[i - 9] = k[i];
  return camera;
}

// A two-camera rig's calibration beside a TUM-layout index, as ScanNet's and Azure Kinect
// exports write it: intrinsic_color.txt and intrinsic_depth.txt (K, then distortion) and
// extrinsic_depth_to_color.txt (4x4, x_color = R x_depth + t; identity when absent). Those
// exports store depth in millimetres. nullopt without both intrinsics files or when they are
// malformed or unusable.
std::optional<RgbdCalibration> ReadRigIntrinsics(const fs::path& dir, const FrameRecord& first) {
  if (!PathExists(dir / "intrinsic_color.txt") || !PathExists(dir / "intrinsic_depth.txt")) return std::nullopt;
  RgbdCalibration calibration;
  const auto color = ReadCameraMatrixFile(dir / "intrinsic_color.txt", first.color_path);
  const auto depth = ReadCameraMatrixFile(dir / "intrinsic_depth.txt", first.depth_path);
  if (!color || !depth) return std::nullopt;
  calibration.color = *color;
  calibration.depth = *depth;
  calibration.depth_units_per_metre = 1000.0;
  calibration.depth_registered_to_color = false;
  if (PathExists(dir / "extrinsic_depth_to_color.txt")) {
    const auto m = ReadNumbersSkippingComments(dir / "extrinsic_depth_to_color.txt");
    if (!m || m->size() != 16) return std::nullopt;
    Rigid3d color_from_depth = Rigid3d::Identity();
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) color_from_depth.linear()(r, c) = (*m)[4 * r + c];
      color_from_depth.translation()(r) = (*m)[4 * r + 3];
    }
    calibration.color_from_depth = Orthonormalized(color_from_depth);
  }
  calibration.source_detail =
      "the dataset's intrinsic_color.txt, intrinsic_depth.txt and extrinsic_depth_to_color.txt (depth in mm)";
  return UsableOrNothing(calibration);
}

absl::StatusOr<Rigid3d> ReadPoseMatrix(const std::string& path) {
  std::ifstream in(path);
  if (!in) return absl::NotFoundError(absl::StrCat("cannot open pose file: ", path));
  Eigen::Matrix4d matrix;
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) {
      if (!(in >> matrix(r, c))) return absl::InvalidArgumentError(absl::StrCat("malformed pose file: ", path));
    }
  }
  Rigid3d pose = Rigid3d::Identity();
  pose.linear() = matrix.topLeftCorner<3, 3>();
  pose.translation() = matrix.topRightCorner<3, 1>();
  return Orthonormalized(pose);
}

// Stray Scanner's export (https://docs.strayrobots.io/apps/scanner/format.html): depth/NNNNNN.png
// (16-bit millimetres, 256x192 on an iPhone), confidence/NNNNNN.png (0, 1, 2), camera_matrix.csv
// (the colour camera's 3x3 K, comma-separated), odometry.csv (`timestamp, frame, x, y, z, qx, qy,
// qz, qw` per frame: ARKit's device poses) and the colour as rgb.mp4. Video is not decoded here
// (OpenCV's videoio is not a dependency): the colour must be extracted to rgb/NNNNNN.jpg (or
// .png) first, which the error says how. odometry.csv's timestamps are the frames' (else i / fps);
// its poses are not used (the odometry's prior from the device is issue 25 item 2's next step).
absl::StatusOr<std::vector<FrameRecord>> ReadStrayFrames(const fs::path& dir, double fps, bool* stamped) {
  const std::vector<std::string> depths = ListFiles(dir / "depth", {".png"});
  if (depths.empty()) return absl::InvalidArgumentError(absl::StrCat((dir / "depth").string(), ": no depth images"));
  if (!IsDirectory(dir / "rgb")) {
    return absl::InvalidArgumentError(absl::StrCat(
        dir.string(), ": no rgb/ folder of colour frames",
        PathExists(dir / "rgb.mp4")
            ? absl::StrCat(" (the colour is a video; extract it with `ffmpeg -i ", (dir / "rgb.mp4").string(),
                           " -start_number 0 ", (dir / "rgb").string(), "/%06d.jpg`)")
            : std::string()));
  }
  // odometry.csv: frame number -> timestamp.
  std::map<long, double> stamp_of;
  if (std::ifstream odometry(dir / "odometry.csv"); odometry) {
    std::string line;
    while (std::getline(odometry, line)) {
      std::replace(line.begin(), line.end(), ',', ' ');
      std::istringstream fields(line);
      double timestamp = 0.0;
      long frame = 0;
      if (fields >> timestamp >> frame && std::isfinite(timestamp)) stamp_of[frame] = timestamp;  // a header fails
    }
  }
  *stamped = !stamp_of.empty();
  std::vector<FrameRecord> frames;
  for (size_t i = 0; i < depths.size(); ++i) {
    const fs::path depth(depths[i]);
    const std::string stem = depth.stem().string();
    std::string color = (dir / "rgb" / (stem + ".jpg")).string();
    if (!PathExists(color)) color = (dir / "rgb" / (stem + ".png")).string();
    const fs::path confidence = dir / "confidence" / (stem + ".png");
    double t = static_cast<double>(i) / fps;
    if (*stamped) {
      char* end = nullptr;
      const long number = std::strtol(stem.c_str(), &end, 10);
      const auto found = stamp_of.find(number);
      if (end == stem.c_str() || *end != '\0' || found == stamp_of.end()) {
        return absl::InvalidArgumentError(
            absl::StrCat((dir / "odometry.csv").string(), ": no timestamp for frame ", stem));
      }
      t = found->second;
    }
    frames.push_back({t, t, color, depth.string(), PathExists(confidence) ? confidence.string() : std::string()});
  }
  return frames;
}

// A phone's depth is registered to its colour camera at a lower resolution: the depth camera is
// the colour camera scaled to the depth image's size (pixel centres kept: c' = (c + 0.5) s - 0.5),
// the same pose. Both sizes come from the first frame's image headers.
absl::StatusOr<std::optional<RgbdCalibration>> ReadStrayIntrinsics(const fs::path& dir, const FrameRecord& first) {
  const fs::path file = dir / "camera_matrix.csv";
  const std::optional<std::vector<double>> numbers = ReadNumbersSkippingComments(file);
  if (!numbers || numbers->size() != 9) {
    return absl::InvalidArgumentError(absl::StrCat(file.string(), ": expected a 3x3 matrix"));
  }
  const std::vector<double>& k = *numbers;
  const std::optional<cv::Size> color_size = ImageFileSize(first.color_path);
  const std::optional<cv::Size> depth_size = ImageFileSize(first.depth_path);
  if (!color_size || !depth_size) {
    return absl::InvalidArgumentError(
        absl::StrCat("cannot read the image size of ", first.color_path, " or ", first.depth_path));
  }
  RgbdCalibration calibration =
      CalibrationFromIntrinsics(k[0], k[4], k[2], k[5], color_size->width, color_size->height, 1000.0);
  const double sx = static_cast<double>(depth_size->width) / color_size->width;
  const double sy = static_cast<double>(depth_size->height) / color_size->height;
  calibration.depth.width = depth_size->width;
  calibration.depth.height = depth_size->height;
  calibration.depth.fx = k[0] * sx;
  calibration.depth.fy = k[4] * sy;
  calibration.depth.cx = (k[2] + 0.5) * sx - 0.5;
  calibration.depth.cy = (k[5] + 0.5) * sy - 0.5;
  calibration.depth_registered_to_color = false;  // the same camera, but another pixel grid
  calibration.source_detail =
      absl::StrCat("Stray Scanner camera_matrix.csv (the colour camera; the depth camera is it scaled to ",
                   depth_size->width, "x", depth_size->height, ", millimetres)");
  const std::optional<RgbdCalibration> usable = UsableOrNothing(calibration);
  if (!usable) return absl::InvalidArgumentError(absl::StrCat(file.string(), ": unusable intrinsics"));
  return usable;
}

DatasetFormat DetectFormat(const fs::path& dir) {
  if (PathExists(dir / "rgb.txt") && PathExists(dir / "depth.txt")) return DatasetFormat::kTum;
  if (PathExists(dir / "camera_matrix.csv") && IsDirectory(dir / "depth")) return DatasetFormat::kStray;
  if (IsDirectory(dir / "depth") && (IsDirectory(dir / "color") || IsDirectory(dir / "image"))) {
    return DatasetFormat::kRedwood;
  }
  for (const fs::path& entry : FolderEntries(dir, /*regular_files_only=*/false)) {
    if (absl::EndsWith(entry.filename().string(), ".depth.png")) return DatasetFormat::kSevenScenes;
  }
  return DatasetFormat::kAuto;
}

}  // namespace

absl::StatusOr<DatasetFormat> ParseDatasetFormat(const std::string& name) {
  if (name == "auto") return DatasetFormat::kAuto;
  if (name == "tum") return DatasetFormat::kTum;
  if (name == "redwood") return DatasetFormat::kRedwood;
  if (name == "7scenes") return DatasetFormat::kSevenScenes;
  if (name == "stray") return DatasetFormat::kStray;
  return absl::InvalidArgumentError(
      absl::StrCat("unknown dataset format '", name, "' (expected auto, tum, redwood, 7scenes or stray)"));
}

std::string DatasetFormatName(DatasetFormat format) {
  switch (format) {
    case DatasetFormat::kTum: return "tum";
    case DatasetFormat::kRedwood: return "redwood";
    case DatasetFormat::kSevenScenes: return "7scenes";
    case DatasetFormat::kStray:
      return "stray";
    case DatasetFormat::kAuto: break;
  }
  return "auto";
}

bool DatasetOptions::Check(std::string* why) const {
  if (every < 1) {
    *why = "--every must be >= 1";
    return false;
  }
  if (max_frames < 0) {
    *why = "--max-frames must be >= 0";
    return false;
  }
  if (!(fps > 0)) {
    *why = "--fps must be > 0";
    return false;
  }
  if (min_confidence < 0 || min_confidence > 255) {
    *why = "the confidence threshold must be in [0, 255]";
    return false;
  }
  if (!(max_association_dt > 0)) {
    *why = "the association window must be > 0 s";
    return false;
  }
  return true;
}

std::optional<RgbdCalibration> TumDefaultCalibration(const std::string& folder_name) {
  // Published by the benchmark for the colour camera; the depth images are registered to it.
  RgbdCalibration calibration;
  if (absl::StrContains(folder_name, "freiburg1")) {
    calibration = CalibrationFromIntrinsics(517.3, 516.5, 318.6, 255.3, 640, 480, 5000.0);
    calibration.color.distortion = {0.2624, -0.9531, -0.0054, 0.0026, 1.1633};
    calibration.source_detail = "TUM RGB-D Freiburg 1 (the benchmark's published colour intrinsics and distortion; "
                                "depth registered, 5000 units per metre)";
  } else if (absl::StrContains(folder_name, "freiburg2")) {
    // The benchmark's depth files say 5000 units per metre, but the Freiburg 2 Kinect's depth is
    // off by about 4 %: ORB-SLAM2's published settings for it (Examples/RGB-D/TUM2.yaml) read it
    // with a factor of 5208, which took ORB-SLAM2 from 1.04 to 0.57 cm ATE on a held-out fr2 scan.
    calibration = CalibrationFromIntrinsics(520.9, 521.0, 325.1, 249.7, 640, 480, 5208.0);
    calibration.color.distortion = {0.2312, -0.7849, -0.0033, -0.0001, 0.9172};
    calibration.source_detail = "TUM RGB-D Freiburg 2 (the benchmark's published colour intrinsics and distortion; "
                                "depth registered, 5208 units per metre as ORB-SLAM2's TUM2 settings)";
  } else if (absl::StrContains(folder_name, "freiburg3")) {
    // Freiburg 3's images are published undistorted (the benchmark gives zero distortion).
    calibration = CalibrationFromIntrinsics(535.4, 539.2, 320.1, 247.6, 640, 480, 5000.0);
    calibration.source_detail = "TUM RGB-D Freiburg 3 (the benchmark's published intrinsics of its undistorted "
                                "images; depth registered, 5000 units per metre)";
  } else {
    return std::nullopt;
  }
  calibration.depth = calibration.color;
  calibration.source = "published";
  return calibration;
}

absl::StatusOr<Dataset> Dataset::Open(const std::string& path, const DatasetOptions& options) {
  std::string why;
  if (!options.Check(&why)) return absl::InvalidArgumentError(why);
  const fs::path dir(path);
  if (!IsDirectory(dir)) return absl::NotFoundError(absl::StrCat("dataset folder not found: ", path));

  Dataset dataset;
  dataset.path_ = path;
  dataset.format_ = options.format == DatasetFormat::kAuto ? DetectFormat(dir) : options.format;
  std::vector<FrameRecord> all;
  std::optional<RgbdCalibration> in_dataset;
  std::vector<std::string> pose_files;

  switch (dataset.format_) {
    case DatasetFormat::kTum: {
      ASSIGN_OR_RETURN(const auto colors, ReadTumIndex(dir, "rgb.txt"));
      ASSIGN_OR_RETURN(const auto depths, ReadTumIndex(dir, "depth.txt"));
      all = AssociateByTimestamp(colors, depths, options.max_association_dt);
      if (!all.empty()) in_dataset = ReadRigIntrinsics(dir, all.front());
      if (PathExists(dir / "groundtruth.txt")) {
        dataset.ground_truth_path_ = (dir / "groundtruth.txt").string();
        ASSIGN_OR_RETURN(dataset.ground_truth_, ReadTumTrajectory(dataset.ground_truth_path_));
      }
      break;
    }
    case DatasetFormat::kRedwood: {
      const fs::path color_dir = IsDirectory(dir / "color") ? dir / "color" : dir / "image";
      const auto colors = ListFiles(color_dir, {".png", ".jpg", ".jpeg"});
      const auto depths = ListFiles(dir / "depth", {".png"});
      if (colors.size() != depths.size()) {
        return absl::InvalidArgumentError(absl::StrCat(path, ": ", colors.size(), " colour images but ",
                                                       depths.size(), " depth images"));
      }
      for (size_t i = 0; i < colors.size(); ++i) {
        const double t = static_cast<double>(i) / options.fps;
        all.push_back({t, t, colors[i], depths[i], {}});
      }
      in_dataset = ReadOpen3dIntrinsics(dir / "camera_intrinsic.json");
      break;
    }
    case DatasetFormat::kSevenScenes: {
      const std::regex depth_name(R"(frame-(\d+)\.depth\.png)");
      std::vector<std::string> depths;
      for (const fs::path& entry : FolderEntries(dir, /*regular_files_only=*/false)) {
        if (std::regex_match(entry.filename().string(), depth_name)) depths.push_back(entry.string());
      }
      std::sort(depths.begin(), depths.end());
      for (size_t i = 0; i < depths.size(); ++i) {
        const std::string stem = depths[i].substr(0, depths[i].size() - std::string(".depth.png").size());
        std::string color = stem + ".color.png";
        if (!PathExists(color) && PathExists(stem + ".color.jpg")) color = stem + ".color.jpg";
        const double t = static_cast<double>(i) / options.fps;
        all.push_back({t, t, color, depths[i], {}});
        pose_files.push_back(stem + ".pose.txt");
      }
      in_dataset = ReadMatrixIntrinsics(dir / "camera-intrinsics.txt");
      if (in_dataset) {
        in_dataset->source_detail =
            "7-Scenes camera-intrinsics.txt (the depth camera's; the colour camera is taken to be the same and "
            "registered, which the dataset does not calibrate)";
      } else {
        in_dataset = CalibrationFromIntrinsics(585.0, 585.0, 320.0, 240.0, 640, 480, 1000.0);
        in_dataset->source = "published";
        in_dataset->source_detail =
            "7-Scenes' published depth intrinsics 585/585/320/240 (no camera-intrinsics.txt; the colour camera is "
            "taken to be the same and registered, which the dataset does not calibrate)";
      }
      break;
    }
    case DatasetFormat::kStray: {
      ASSIGN_OR_RETURN(all, ReadStrayFrames(dir, options.fps, &dataset.timestamps_from_dataset_));
      ASSIGN_OR_RETURN(in_dataset, ReadStrayIntrinsics(dir, all.front()));
      break;
    }
    case DatasetFormat::kAuto:
      return absl::InvalidArgumentError(absl::StrCat(
          "cannot tell the layout of ", path,
          ": expected rgb.txt + depth.txt (tum), color/ + depth/ (redwood) or frame-*.depth.png (7scenes)"));
  }

  for (size_t i = 0; i < all.size(); i += options.every) {
    if (options.max_frames > 0 && dataset.records_.size() >= static_cast<size_t>(options.max_frames)) break;
    dataset.records_.push_back(all[i]);
    if (!pose_files.empty() && PathExists(pose_files[i])) {
      ASSIGN_OR_RETURN(const Rigid3d pose, ReadPoseMatrix(pose_files[i]));
      dataset.ground_truth_.push_back({all[i].color_timestamp, pose});
    }
  }
  if (dataset.records_.empty()) return absl::InvalidArgumentError(absl::StrCat("no frames found in ", path));

  if (!options.calibration_file.empty()) {
    ASSIGN_OR_RETURN(dataset.calibration_, ReadCalibration(options.calibration_file));
    dataset.calibration_.source = "file";
    dataset.calibration_.source_detail = options.calibration_file;
  } else if (in_dataset) {
    dataset.calibration_ = *in_dataset;
    if (dataset.calibration_.source.empty()) dataset.calibration_.source = "dataset";
    if (dataset.calibration_.source_detail.empty()) dataset.calibration_.source_detail = "the dataset's intrinsics file";
  } else {
    const std::string folder = fs::absolute(dir).lexically_normal().string();
    auto tum = TumDefaultCalibration(folder);
    if (tum) {
      dataset.calibration_ = *tum;
    } else {
      // Redwood / PrimeSense defaults, as Open3D uses them: right for a PrimeSense-class sensor at
      // 640x480 within a few per cent, wrong for anything else, so the job warns.
      dataset.calibration_ = CalibrationFromIntrinsics(525.0, 525.0, 319.5, 239.5, 640, 480,
                                                       dataset.format_ == DatasetFormat::kTum ? 5000.0 : 1000.0);
      dataset.calibration_.source = "fallback";
      dataset.calibration_.source_detail = absl::StrCat(
          "generic PrimeSense defaults 525/525/319.5/239.5, ", dataset.calibration_.depth_units_per_metre,
          " units per metre (no calibration file, none in the dataset, and the folder names no known camera: "
          "give --calibration)");
    }
  }
  if (dataset.format_ != DatasetFormat::kTum && !dataset.timestamps_from_dataset_) {
    absl::StrAppend(&dataset.calibration_.source_detail, "; timestamps i / ", options.fps,
                    " s (the layout has none; --fps)");
  }
  dataset.min_confidence_ = options.min_confidence;
  dataset.calibration_source_ = dataset.calibration_.source;
  return dataset;
}

absl::StatusOr<RgbdFrame> Dataset::LoadFrame(size_t i) const {
  if (i >= records_.size()) {
    return absl::OutOfRangeError(absl::StrCat("frame ", i, " out of range (", records_.size(), " frames)"));
  }
  const FrameRecord& record = records_[i];
  RgbdFrame frame;
  frame.index = static_cast<int>(i);
  frame.color_timestamp = record.color_timestamp;
  frame.depth_timestamp = record.depth_timestamp;
  for (const std::string* file : {&record.color_path, &record.depth_path}) {
    if (!PathExists(*file)) return absl::NotFoundError(absl::StrCat("image not found: ", *file));
  }
  // Each image's header is held against the calibration's size before it is decoded
  // (image_file.h): a header claiming 100000x100000 pixels aborted `rgbd upload` before.
  const PinholeCamera& color = calibration_.color;
  const PinholeCamera& depth = calibration_.depth;
  ASSIGN_OR_RETURN(frame.color, ReadImageFile(record.color_path, cv::IMREAD_COLOR, cv::Size(color.width, color.height),
                                              "colour image"));
  ASSIGN_OR_RETURN(frame.depth, ReadImageFile(record.depth_path, cv::IMREAD_ANYDEPTH,
                                              cv::Size(depth.width, depth.height), "depth image"));
  if (frame.depth.type() != CV_16UC1) {
    return absl::InvalidArgumentError(absl::StrCat("depth image is not 16-bit single-channel: ", record.depth_path));
  }
  // 7-Scenes marks invalid depth with 65535.
  if (format_ == DatasetFormat::kSevenScenes) frame.depth.setTo(0, frame.depth == 65535);
  if (!record.confidence_path.empty() && min_confidence_ > 0) {
    ASSIGN_OR_RETURN(const cv::Mat confidence, ReadImageFile(record.confidence_path, cv::IMREAD_GRAYSCALE,
                                                             frame.depth.size(), "confidence image"));
    frame.depth.setTo(0, confidence < min_confidence_);
  }
  return frame;
}

}  // namespace rgbd

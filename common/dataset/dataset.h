// Readers for the RGB-D dataset layouts of docs/CONTRACT.md: `tum`, `redwood`, `7scenes`, `auto`,
// and the phone capture layout `stray` (Stray Scanner's export, issue 25 item 2; detected by
// `auto`).
//
// A Dataset is opened once (it lists and associates the frames, resolves the calibration) and
// then loads frames on demand, so a 200-frame sequence costs no memory until it is read.
//
// Intrinsics, in order of precedence: DatasetOptions::calibration_file, a file in the dataset
// (Redwood `camera_intrinsic.json`, 7-Scenes `camera-intrinsics.txt`), the layout's published
// defaults (TUM Freiburg 1/2/3 chosen by the folder name, `freiburg1` etc.).
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "common/dataset/frame.h"
#include "common/geometry/camera.h"
#include "common/geometry/rigid3.h"

namespace rgbd {

enum class DatasetFormat { kAuto, kTum, kRedwood, kSevenScenes, kStray };

absl::StatusOr<DatasetFormat> ParseDatasetFormat(const std::string& name);
std::string DatasetFormatName(DatasetFormat format);

struct DatasetOptions {
  DatasetFormat format = DatasetFormat::kAuto;  // layout; kAuto detects it from the folder
  int every = 1;                // keep every N-th associated frame (>= 1)
  int max_frames = 0;           // keep at most this many frames after `every`; 0 = all
  std::string calibration_file; // overrides the dataset's intrinsics when non-empty
  double fps = 30.0;            // frame rate for layouts without timestamps (redwood, 7scenes)
  // TUM association: colour and depth further apart than this are not paired (seconds).
  double max_association_dt = 0.02;
  // Phone depth with a confidence image (stray: ARKit's 0 low, 1 medium, 2 high): depth of lower
  // confidence is dropped (0). ARKit's low-confidence depth is the interpolated kind, at edges
  // and on dark or far surfaces.
  int min_confidence = 1;

  // Returns false and explains in *why when an option is out of range.
  bool Check(std::string* why) const;
};

// Where a frame's two images are and when they were taken.
struct FrameRecord {
  double color_timestamp = 0.0;
  double depth_timestamp = 0.0;
  std::string color_path;
  std::string depth_path;
  std::string confidence_path;  // a per-pixel depth confidence image (stray), or empty
};

// A timestamped pose of the ground truth (world_from_camera of the colour camera).
struct StampedPose {
  double timestamp = 0.0;
  Rigid3d world_from_camera = Rigid3d::Identity();
};

// Returns the published calibration for a TUM sequence from its folder name
// (freiburg1 / freiburg2 / freiburg3), or nullopt when the name carries none.
std::optional<RgbdCalibration> TumDefaultCalibration(const std::string& folder_name);

class Dataset {
 public:
  // Lists the frames of `path` and resolves its calibration. Fails with a message naming the file
  // when an index file is missing or malformed, or when no frame is found.
  static absl::StatusOr<Dataset> Open(const std::string& path, const DatasetOptions& options = {});

  DatasetFormat format() const { return format_; }
  const std::string& path() const { return path_; }
  const RgbdCalibration& calibration() const { return calibration_; }
  // Where the calibration came from: "file", "dataset", "published" or "fallback"
  // (RgbdCalibration::source; the detail is calibration().source_detail).
  const std::string& calibration_source() const { return calibration_source_; }
  size_t size() const { return records_.size(); }
  const std::vector<FrameRecord>& records() const { return records_; }
  // The ground truth shipped with the dataset (TUM groundtruth.txt, 7-Scenes pose files); empty
  // when there is none.
  const std::vector<StampedPose>& ground_truth() const { return ground_truth_; }
  // Path of a TUM-format ground-truth file when the dataset has one (TUM), else empty.
  const std::string& ground_truth_path() const { return ground_truth_path_; }

  // Reads frame i (0 <= i < size()). Fails, naming the file, when an image is missing or
  // unreadable, when its size differs from the calibration's, or when the depth is not 16-bit.
  absl::StatusOr<RgbdFrame> LoadFrame(size_t i) const;

 private:
  DatasetFormat format_ = DatasetFormat::kAuto;
  std::string path_;
  RgbdCalibration calibration_;
  std::string calibration_source_;
  std::vector<FrameRecord> records_;
  std::vector<StampedPose> ground_truth_;
  std::string ground_truth_path_;
  bool timestamps_from_dataset_ = false;  // a layout that may carry timestamps had them (stray)
  int min_confidence_ = 1;                // DatasetOptions::min_confidence
};

}  // namespace rgbd

// libFuzzer target: the Redwood and 7-Scenes readers of Dataset::Open (common/dataset/dataset.cc),
// the parsers `rgbd upload` and `rgbd reconstruct` run on a user's folder: Redwood's
// camera_intrinsic.json (Open3D's layout) and 7-Scenes' camera-intrinsics.txt (a 3x3 matrix) and
// frame-NNNNNN.pose.txt files (4x4 matrices). (TUM's lists: server/fuzz/dataset_lists_fuzzer.)
//
// Input: byte 0 picks the layout (bit 0: 7-Scenes, else Redwood), whether the layout is named or
// detected (bit 1), and the frame count (bits 2-3: 1..4 frames; bit 4 gives Redwood one colour image
// fewer than depth images). The rest is split at NUL bytes: the intrinsics file, then (7-Scenes)
// one pose file per frame. The images are empty files: Open must list them, LoadFrame must fail.
//
// Oracle beyond "no crash, no sanitizer report": an opened dataset has a usable calibration (sizes
// 1..16384 pixels, finite positive focal lengths, finite principal point, positive depth scale)
// and finite ground-truth poses with an orthonormal, right-handed rotation.
// Build and run: server/fuzz/CMakeLists.txt (server/fuzz/run_fuzzers.sh).
#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <string_view>
#include <vector>

#include "common/dataset/dataset.h"

namespace {

namespace fs = std::filesystem;

void Write(const fs::path& path, std::string_view bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

std::vector<std::string_view> SplitAtNul(std::string_view input) {
  std::vector<std::string_view> parts;
  while (true) {
    const size_t nul = input.find('\0');
    parts.push_back(input.substr(0, nul));
    if (nul == std::string_view::npos) return parts;
    input.remove_prefix(nul + 1);
  }
}

bool Usable(const rgbd::PinholeCamera& camera) {
  return camera.width >= 1 && camera.width <= 16384 && camera.height >= 1 && camera.height <= 16384 &&
         std::isfinite(camera.fx) && std::isfinite(camera.fy) && camera.fx > 0 && camera.fy > 0 &&
         std::isfinite(camera.cx) && std::isfinite(camera.cy);
}

bool RotationOk(const rgbd::Rigid3d& pose) {
  const Eigen::Matrix3d r = pose.linear();
  return r.allFinite() && pose.translation().allFinite() &&
         (r * r.transpose() - Eigen::Matrix3d::Identity()).norm() < 1e-6 && r.determinant() > 0;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  static const fs::path root = [] {
    const fs::path shm = "/dev/shm";
    return (fs::exists(shm) ? shm : fs::temp_directory_path()) / ("rgbd_layout_fuzz_" + std::to_string(::getpid()));
  }();
  const uint8_t control = data[0];
  const bool seven_scenes = (control & 1) != 0;
  const bool detect = (control & 2) != 0;
  const int frames = 1 + ((control >> 2) & 3);
  const bool unequal = (control & 16) != 0;
  const auto parts = SplitAtNul(std::string_view(reinterpret_cast<const char*>(data) + 1, size - 1));

  std::error_code ec;
  fs::remove_all(root, ec);
  fs::create_directories(root);
  if (seven_scenes) {
    Write(root / "camera-intrinsics.txt", parts[0]);
    for (int i = 0; i < frames; ++i) {
      char stem[32];
      std::snprintf(stem, sizeof(stem), "frame-%06d", i);
      Write(root / (std::string(stem) + ".depth.png"), "");
      Write(root / (std::string(stem) + ".color.png"), "");
      if (static_cast<size_t>(i + 1) < parts.size()) Write(root / (std::string(stem) + ".pose.txt"), parts[i + 1]);
    }
  } else {
    fs::create_directories(root / "color");
    fs::create_directories(root / "depth");
    Write(root / "camera_intrinsic.json", parts[0]);
    for (int i = 0; i < frames; ++i) {
      char name[32];
      std::snprintf(name, sizeof(name), "%06d.png", i);
      if (!(unequal && i == frames - 1)) Write(root / "color" / name, "");
      Write(root / "depth" / name, "");
    }
  }

  rgbd::DatasetOptions options;
  options.format = detect ? rgbd::DatasetFormat::kAuto
                          : (seven_scenes ? rgbd::DatasetFormat::kSevenScenes : rgbd::DatasetFormat::kRedwood);
  auto dataset = rgbd::Dataset::Open(root.string(), options);
  if (!dataset.ok()) return 0;
  const rgbd::RgbdCalibration& calibration = dataset->calibration();
  if (!Usable(calibration.color) || !Usable(calibration.depth) || !(calibration.depth_units_per_metre > 0) ||
      !std::isfinite(calibration.depth_units_per_metre)) {
    std::abort();
  }
  for (const auto& pose : dataset->ground_truth()) {
    if (!RotationOk(pose.world_from_camera)) std::abort();
  }
  // The images are empty files: loading must fail cleanly.
  if (dataset->size() > 0 && dataset->LoadFrame(0).ok()) std::abort();
  return 0;
}

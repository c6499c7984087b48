// libFuzzer target: the calibration file reader
// (common/dataset/calibration_io.h) that `rgbd upload --calibration` and `rgbd
// reconstruct` feed with user files. The first byte picks the syntax (even:
// YAML, odd: JSON, by the file's extension); the rest is written to a file in
// /dev/shm (or the temp folder) and read back with ReadCalibration. Whatever it
// accepts must be a usable calibration: positive finite sizes and focal
// lengths. Build and run: server/fuzz/CMakeLists.txt.
#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include "common/dataset/calibration_io.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  static const std::string base = [] {
    const std::filesystem::path shm = "/dev/shm";
    const auto dir = std::filesystem::exists(shm) ? shm : std::filesystem::temp_directory_path();
    return (dir / ("rgbd_calib_fuzz_" + std::to_string(::getpid()))).string();
  }();
  const std::string path = base + ((data[0] & 1) ? ".json" : ".yaml");
  {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(data + 1), static_cast<std::streamsize>(size - 1));
  }
  auto calibration = rgbd::ReadCalibration(path);
  if (calibration.ok()) {
    for (const auto* camera : {&calibration->color, &calibration->depth}) {
      if (camera->width <= 0 || camera->height <= 0 || !(camera->fx > 0) || !(camera->fy > 0) ||
          !std::isfinite(camera->fx) || !std::isfinite(camera->fy) || !std::isfinite(camera->cx) ||
          !std::isfinite(camera->cy)) {
        std::abort();
      }
    }
  }
  return 0;
}

// libFuzzer target: the TUM list parsers (`rgb.txt`, `depth.txt` and
// `groundtruth.txt` of a TUM folder, read by `rgbd upload` and `rgbd
// reconstruct`) and the TUM trajectory reader that `rgbd eval` runs on user
// files. The input is split at its first two NUL bytes into rgb.txt, depth.txt
// and groundtruth.txt of a scratch folder (no images: the readers must cope);
// then Dataset::Open (association included) and ReadTumTrajectory of the third
// part run on it. Build and run: server/fuzz/CMakeLists.txt.
#include <unistd.h>

#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <string_view>

#include "common/dataset/dataset.h"
#include "common/dataset/trajectory_io.h"

namespace {

void Write(const std::filesystem::path& path, std::string_view bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const std::filesystem::path dir = [] {
    const std::filesystem::path shm = "/dev/shm";
    const auto root = std::filesystem::exists(shm) ? shm : std::filesystem::temp_directory_path();
    auto d = root / ("rgbd_tum_fuzz_" + std::to_string(::getpid()));
    std::filesystem::create_directories(d);
    return d;
  }();
  std::string_view input(reinterpret_cast<const char*>(data), size);
  std::string_view parts[3];
  for (int i = 0; i < 2; ++i) {
    const size_t nul = input.find('\0');
    parts[i] = input.substr(0, nul);
    input = nul == std::string_view::npos ? std::string_view() : input.substr(nul + 1);
  }
  parts[2] = input;
  Write(dir / "rgb.txt", parts[0]);
  Write(dir / "depth.txt", parts[1]);
  Write(dir / "groundtruth.txt", parts[2]);
  auto dataset = rgbd::Dataset::Open(dir.string());
  if (dataset.ok()) {
    // Every associated frame names two image files (they do not exist here:
    // loading must fail cleanly, naming the file).
    for (size_t i = 0; i < dataset->size() && i < 4; ++i) {
      if (dataset->LoadFrame(i).ok()) std::abort();
    }
  }
  (void)rgbd::ReadTumTrajectory((dir / "groundtruth.txt").string());
  return 0;
}

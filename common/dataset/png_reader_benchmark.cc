// PNG decoding of the TUM frames: libdeflate fast path (ReadPng) against
// OpenCV's imread, per frame, on the same files. ../shared/data must be beside
// the repository (run from its root).
#include <benchmark/benchmark.h>

#include <algorithm>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <vector>

#include "common/dataset/png_reader.h"

namespace {

namespace fs = std::filesystem;

std::vector<std::string> Files(const char* folder) {
  std::vector<std::string> files;
  const fs::path root = fs::path("../shared/data/tum/rgbd_dataset_freiburg1_rpy") / folder;
  if (!fs::exists(root)) return files;
  for (const auto& entry : fs::directory_iterator(root)) files.push_back(entry.path().string());
  std::sort(files.begin(), files.end());
  files.resize(std::min<size_t>(files.size(), 50));
  return files;
}

// Arg: 0 = colour, 1 = depth.
void Decode(benchmark::State& state, bool fast) {
  const bool depth = state.range(0) == 1;
  const std::vector<std::string> files = Files(depth ? "depth" : "rgb");
  if (files.empty()) {
    state.SkipWithError("../shared/data/tum/rgbd_dataset_freiburg1_rpy not found");
    return;
  }
  const int flags = depth ? cv::IMREAD_ANYDEPTH : cv::IMREAD_COLOR;
  size_t i = 0;
  for (auto _ : state) {
    const cv::Mat image = fast ? rgbd::ReadPng(files[i], flags) : cv::imread(files[i], flags);
    benchmark::DoNotOptimize(image.data);
    i = (i + 1) % files.size();
  }
  state.SetLabel(depth ? "depth 16-bit" : "colour 8-bit RGB");
}

void BM_ReadPngFast(benchmark::State& state) { Decode(state, true); }
void BM_ImreadOpenCv(benchmark::State& state) { Decode(state, false); }

BENCHMARK(BM_ReadPngFast)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_ImreadOpenCv)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();

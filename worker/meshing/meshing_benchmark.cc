// Marching cubes, component removal and decimation over a volume fused from the TUM fr1/rpy depth
// frames (ground-truth poses, 1 cm voxels). Run: build/bench/meshing_benchmark
#include <benchmark/benchmark.h>

#include "worker/fusion/internal/tum_frames.h"
#include "worker/fusion/tsdf_volume.h"
#include "worker/meshing/decimate.h"
#include "worker/meshing/marching_cubes.h"
#include "worker/meshing/mesh_cleanup.h"

namespace rgbd {
namespace {

const TsdfVolume& FusedVolume() {
  static const TsdfVolume volume = [] {
    TsdfOptions options;
    options.voxel_size = 0.01;
    options.truncation = 0.04;
    TsdfVolume fused(options);
    const PinholeCamera camera = internal::Freiburg1Camera();
    for (const auto& frame : internal::LoadTumRpy(60, 3)) {
      fused.Integrate(frame.depth_m, frame.color_bgr, camera, frame.world_from_camera);
    }
    return fused;
  }();
  return volume;
}

void BM_ExtractMesh(benchmark::State& state) {
  const TsdfVolume& volume = FusedVolume();
  if (volume.num_blocks() == 0) {
    state.SkipWithError("TUM fr1/rpy not found");
    return;
  }
  size_t triangles = 0, vertices = 0;
  for (auto _ : state) {
    const TriangleMesh mesh = ExtractMesh(volume);
    triangles = mesh.num_triangles();
    vertices = mesh.num_vertices();
  }
  state.counters["blocks"] = static_cast<double>(volume.num_blocks());
  state.counters["volume_MB"] = volume.memory_bytes() / 1048576.0;
  state.counters["vertices"] = static_cast<double>(vertices);
  state.counters["triangles"] = static_cast<double>(triangles);
}
BENCHMARK(BM_ExtractMesh)->Unit(benchmark::kMillisecond)->MeasureProcessCPUTime()->UseRealTime();

void BM_RemoveSmallComponents(benchmark::State& state) {
  const TriangleMesh mesh = ExtractMesh(FusedVolume());
  size_t removed = 0;
  for (auto _ : state) {
    state.PauseTiming();
    TriangleMesh copy = mesh;
    state.ResumeTiming();
    removed = RemoveSmallComponents(&copy).removed_triangles;
  }
  state.counters["removed_triangles"] = static_cast<double>(removed);
}
BENCHMARK(BM_RemoveSmallComponents)->Unit(benchmark::kMillisecond)->UseRealTime();

// Decimation with the error bound in tenths of a millimetre (50 = 5 mm = half a voxel).
void BM_Decimate(benchmark::State& state) {
  TriangleMesh mesh = ExtractMesh(FusedVolume());
  RemoveSmallComponents(&mesh);
  DecimationOptions options;
  options.max_error = state.range(0) * 1e-4;
  size_t after = 0;
  for (auto _ : state) {
    state.PauseTiming();
    TriangleMesh copy = mesh;
    state.ResumeTiming();
    after = Decimate(&copy, options).triangles_after;
  }
  state.counters["triangles_before"] = static_cast<double>(mesh.num_triangles());
  state.counters["triangles_after"] = static_cast<double>(after);
}
BENCHMARK(BM_Decimate)->Arg(10)->Arg(50)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(2);

}  // namespace
}  // namespace rgbd

BENCHMARK_MAIN();

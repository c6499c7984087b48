// Draco encode/decode and PLY encode of the mesh of a volume fused from TUM fr1/rpy (60 frames,
// every 3rd, ground-truth poses, 1 cm voxels), raw and after component removal + decimation at
// half a voxel. Reports the Draco / float32-PLY size ratio. Run: build/bench/export_benchmark
#include <benchmark/benchmark.h>

#include "worker/export/draco_codec.h"
#include "worker/export/ply_io.h"
#include "worker/fusion/internal/tum_frames.h"
#include "worker/meshing/decimate.h"
#include "worker/meshing/marching_cubes.h"
#include "worker/meshing/mesh_cleanup.h"

namespace rgbd {
namespace {

// 0: marching-cubes mesh; 1: after RemoveSmallComponents + Decimate(max_error = 5 mm).
const TriangleMesh& Mesh(int variant) {
  static const std::array<TriangleMesh, 2> meshes = [] {
    TsdfOptions options;
    TsdfVolume volume(options);
    const PinholeCamera camera = internal::Freiburg1Camera();
    for (const auto& frame : internal::LoadTumRpy(60, 3)) {
      volume.Integrate(frame.depth_m, frame.color_bgr, camera, frame.world_from_camera);
    }
    std::array<TriangleMesh, 2> result;
    result[0] = ExtractMesh(volume);
    result[1] = result[0];
    RemoveSmallComponents(&result[1]);
    DecimationOptions decimation;
    decimation.max_error = 0.005;
    Decimate(&result[1], decimation);
    return result;
  }();
  return meshes[variant];
}

void BM_EncodeDraco(benchmark::State& state) {
  const TriangleMesh& mesh = Mesh(static_cast<int>(state.range(0)));
  if (mesh.empty()) {
    state.SkipWithError("TUM fr1/rpy not found");
    return;
  }
  DracoOptions options;
  options.position_bits = static_cast<int>(state.range(1));
  options.compression_level = static_cast<int>(state.range(2));
  if (state.range(3) >= 0) options.normal_bits = static_cast<int>(state.range(3));
  TriangleMesh without_colors;
  if (state.range(4) == 0) {
    without_colors = mesh;
    without_colors.colors.clear();
  }
  const TriangleMesh& encoded_mesh = state.range(4) == 0 ? without_colors : mesh;
  size_t bytes = 0;
  for (auto _ : state) {
    auto encoded = EncodeDraco(encoded_mesh, options);
    if (!encoded.ok()) {
      state.SkipWithError(std::string(encoded.status().message()).c_str());
      return;
    }
    bytes = encoded->size();
  }
  state.counters["vertices"] = static_cast<double>(mesh.num_vertices());
  state.counters["triangles"] = static_cast<double>(mesh.num_triangles());
  state.counters["drc_MB"] = bytes / 1048576.0;
  state.counters["ply_MB"] = PlySize(mesh) / 1048576.0;
  state.counters["ply_over_drc"] = static_cast<double>(PlySize(mesh)) / static_cast<double>(bytes);
}
// Args: mesh variant, position bits, compression level, normal bits (-1 = default 8, 0 = none),
// colours (1 = with). The size ratio is always against the float32 PLY of the full mesh.
BENCHMARK(BM_EncodeDraco)
    ->ArgsProduct({{0, 1}, {11, 14}, {7, 10}, {-1}, {1}})
    ->ArgsProduct({{0}, {11}, {4, 5, 6, 7}, {6}, {1}})  // the pipeline's normal bits, level by level
    ->Args({1, 11, 10, 6, 1})
    ->Args({1, 11, 10, 0, 1})
    ->Args({1, 11, 10, 0, 0})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

void BM_DecodeDraco(benchmark::State& state) {
  const TriangleMesh& mesh = Mesh(1);
  if (mesh.empty()) {
    state.SkipWithError("TUM fr1/rpy not found");
    return;
  }
  const std::string bytes = EncodeDraco(mesh).value();
  for (auto _ : state) benchmark::DoNotOptimize(DecodeDraco(bytes));
}
BENCHMARK(BM_DecodeDraco)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_EncodePly(benchmark::State& state) {
  const TriangleMesh& mesh = Mesh(1);
  for (auto _ : state) benchmark::DoNotOptimize(EncodePly(mesh));
}
BENCHMARK(BM_EncodePly)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
}  // namespace rgbd

BENCHMARK_MAIN();

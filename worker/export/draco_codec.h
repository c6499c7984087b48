// Draco (Google's mesh compression, edgebreaker connectivity coding and quantised, predicted
// attributes) for TriangleMesh: the `mesh.drc` and `mesh_depth_only.drc` artifacts. Positions,
// normals (when present) and 8-bit RGB colours (when present) are stored as per-vertex attributes.
#pragma once

#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "worker/meshing/triangle_mesh.h"

namespace rgbd {

struct DracoOptions {
  // Position quantisation, bits per coordinate over the mesh's bounding box (1..30). 14 bits
  // over a 4 m scene is a step of 0.25 mm, well under the 1 cm voxel.
  int position_bits = 14;
  // Normal quantisation bits (octahedral, 1..30); 0 drops the normals. 7 bits: within ~1 deg.
  int normal_bits = 7;
  // 0 (fastest) .. 10 (smallest); Draco's speed options are 10 - level.
  int compression_level = 7;
  // Additive: colour bits per channel kept (1..8; 8 = lossless). Below 8 each channel is rounded
  // to the centre of its 2^(8 - bits) bin before encoding (error <= 2^(7 - bits) levels), which
  // Draco's entropy coder turns into fewer bits; the decoder needs nothing special.
  int color_bits = 6;
  bool Check(std::string* why) const;
};

absl::StatusOr<std::string> EncodeDraco(const TriangleMesh& mesh, const DracoOptions& options = {});
absl::StatusOr<TriangleMesh> DecodeDraco(const std::string& bytes);

absl::Status WriteDraco(const std::string& path, const TriangleMesh& mesh,
                        const DracoOptions& options = {});
absl::StatusOr<TriangleMesh> ReadDraco(const std::string& path);

}  // namespace rgbd

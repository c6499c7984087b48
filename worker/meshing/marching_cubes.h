// Marching cubes (Lorensen & Cline 1987) over the allocated blocks of a TSDF volume: the surface
// mesh of the depth model (the paper's Fig. 9-10 models are such meshes).
//
// Every cube has 8 neighbouring voxel centres as corners (voxel i is centred on i * voxel_size);
// cubes on a block's positive faces take their corners from the neighbouring blocks (FindBlock), so
// the mesh has no seams. A vertex sits on every cube edge whose TSDF changes sign, at the linear
// zero crossing; vertices on the same grid edge are shared between the cubes around it (welded),
// so the mesh is indexed with no duplicates. Colours are interpolated like the positions; normals
// are the normalised TSDF gradient (central differences of the voxel grid, interpolated along the
// edge), pointing to the observed free space; triangles are counter-clockwise seen from there.
//
// The case table is built at start-up from first principles (each face's sign pattern gives its
// segments, with the face ambiguity resolved by separating the inside corners on every face, the
// same rule for both cubes sharing a face), so the surface is watertight inside the observed space.
#pragma once

#include <string>

#include "worker/fusion/tsdf_volume.h"
#include "worker/meshing/triangle_mesh.h"

namespace rgbd {

struct MeshingOptions {
  // A voxel counts as observed when its weight is above this (cubes need 8 observed corners).
  float min_weight = 0.0f;
  // Cubes with a sign change whose two TSDF values differ by more than this (in units of the
  // truncation; a true surface crossing between neighbouring voxels differs by ~voxel/truncation)
  // are dropped: they are the +1/-1 seams between free space and the unobserved back of a surface.
  float max_tsdf_jump = 1.0f;
  bool compute_normals = true;  // normals from the TSDF gradient
  bool with_colors = true;      // vertex colours from the voxels
  int threads = 0;              // 0 = hardware concurrency
  bool Check(std::string* why) const;
};

// The mesh of the zero level set of `volume` (world frame, metres).
TriangleMesh ExtractMesh(const TsdfVolume& volume, const MeshingOptions& options = {});

namespace internal {
// The triangles of marching-cubes case `config` (bit c set = corner c inside, i.e. TSDF < 0;
// corner c is at offset (c & 1, c >> 1 & 1, c >> 2 & 1)) as edge indices, three per triangle.
// Edge e joins corners kCubeEdges[e][0] and kCubeEdges[e][1].
const std::vector<int>& MarchingCubesTriangles(int config);
extern const int kCubeEdges[12][2];
}  // namespace internal

}  // namespace rgbd

#include "worker/meshing/marching_cubes.h"

#include <array>
#include <cmath>
#include <sstream>

#include "worker/fusion/internal/block_hash.h"
#include "worker/fusion/internal/parallel_for.h"

namespace rgbd {
namespace internal {

const int kCubeEdges[12][2] = {{0, 1}, {2, 3}, {4, 5}, {6, 7},   // along x
                               {0, 2}, {1, 3}, {4, 6}, {5, 7},   // along y
                               {0, 4}, {1, 5}, {2, 6}, {3, 7}};  // along z

namespace {

int EdgeIndex(int a, int b) {
  for (int e = 0; e < 12; ++e) {
    if ((kCubeEdges[e][0] == a && kCubeEdges[e][1] == b) ||
        (kCubeEdges[e][0] == b && kCubeEdges[e][1] == a)) {
      return e;
    }
  }
  return -1;
}

// Builds the 256 cases. On every face (corners counter-clockwise seen from outside the cube) a
// segment runs from each crossing entering the inside (outside corner -> inside corner) to the
// next crossing: the inside stays on the segment's right, inside corners of an ambiguous face are
// separated, and every crossing point gets exactly one outgoing and one incoming segment (it
// enters on one of its two faces and leaves on the other). Chaining the segments gives closed
// loops, fanned into triangles whose normals point to the outside corners.
std::array<std::vector<int>, 256> BuildTable() {
  std::array<std::array<int, 4>, 6> faces;
  int face = 0;
  for (int k = 0; k < 3; ++k) {
    const int i = (k + 1) % 3, j = (k + 2) % 3;
    for (int side = 0; side < 2; ++side) {
      const int square[4][2] = {{0, 0}, {1, 0}, {1, 1}, {0, 1}};
      std::array<int, 4> corners;
      for (int q = 0; q < 4; ++q) {
        corners[q] = (side << k) | (square[q][0] << i) | (square[q][1] << j);
      }
      if (side == 0) std::swap(corners[1], corners[3]);  // reverse the cycle: outward is -k
      faces[face++] = corners;
    }
  }
  std::array<std::vector<int>, 256> table;
  for (int config = 0; config < 256; ++config) {
    auto inside = [config](int corner) { return (config >> corner) & 1; };
    std::array<int, 12> next;
    next.fill(-1);
    for (const auto& corners : faces) {
      std::vector<int> crossings;
      for (int q = 0; q < 4; ++q) {
        if (inside(corners[q]) != inside(corners[(q + 1) % 4])) crossings.push_back(q);
      }
      for (size_t c = 0; c < crossings.size(); ++c) {
        const int q = crossings[c];
        if (inside(corners[q]) || !inside(corners[(q + 1) % 4])) continue;  // not entering
        const int q_next = crossings[(c + 1) % crossings.size()];
        next[EdgeIndex(corners[q], corners[(q + 1) % 4])] =
            EdgeIndex(corners[q_next], corners[(q_next + 1) % 4]);
      }
    }
    std::array<bool, 12> visited{};
    for (int start = 0; start < 12; ++start) {
      if (next[start] < 0 || visited[start]) continue;
      std::vector<int> loop;
      for (int e = start; !visited[e]; e = next[e]) {
        visited[e] = true;
        loop.push_back(e);
      }
      for (size_t t = 1; t + 1 < loop.size(); ++t) {
        table[config].push_back(loop[0]);
        table[config].push_back(loop[t]);
        table[config].push_back(loop[t + 1]);
      }
    }
  }
  return table;
}

}  // namespace

const std::vector<int>& MarchingCubesTriangles(int config) {
  static const std::array<std::vector<int>, 256> table = BuildTable();
  return table[config & 255];
}

}  // namespace internal

bool MeshingOptions::Check(std::string* why) const {
  std::ostringstream error;
  if (min_weight < 0.0f) error << "min_weight must be >= 0; ";
  if (!(max_tsdf_jump > 0.0f)) error << "max_tsdf_jump must be > 0; ";
  if (threads < 0) error << "threads must be >= 0; ";
  if (why != nullptr) *why = error.str();
  return error.str().empty();
}

namespace {

inline int LocalVoxel(int x, int y, int z) {
  return (x & 7) + kBlockSize * ((y & 7) + kBlockSize * (z & 7));
}

// Key of the grid edge starting at voxel (x, y, z) along `axis`: 20 bits per coordinate.
inline uint64_t EdgeKey(int x, int y, int z, int axis) {
  constexpr int64_t kOffset = int64_t{1} << 19;
  constexpr uint64_t kMask = (uint64_t{1} << 20) - 1;
  const uint64_t packed = (static_cast<uint64_t>(x + kOffset) & kMask) |
                          ((static_cast<uint64_t>(y + kOffset) & kMask) << 20) |
                          ((static_cast<uint64_t>(z + kOffset) & kMask) << 40);
  return (packed << 2) | static_cast<uint64_t>(axis);
}

// Voxel lookups with a one-block cache (the gradient stencil mostly stays in one block).
class VoxelSampler {
 public:
  explicit VoxelSampler(const TsdfVolume& volume) : volume_(volume) {}
  const TsdfVoxel* Get(int x, int y, int z) {
    const Eigen::Vector3i block(x >> 3, y >> 3, z >> 3);
    if (block != cached_index_ || !cached_valid_) {
      cached_block_ = volume_.FindBlock(block);
      cached_index_ = block;
      cached_valid_ = true;
    }
    return cached_block_ == nullptr ? nullptr : &cached_block_->voxels[LocalVoxel(x, y, z)];
  }

 private:
  const TsdfVolume& volume_;
  Eigen::Vector3i cached_index_ = Eigen::Vector3i::Zero();
  const TsdfBlock* cached_block_ = nullptr;
  bool cached_valid_ = false;
};

// TSDF gradient at a voxel by central differences (one-sided where a neighbour is unobserved).
Eigen::Vector3f VoxelGradient(VoxelSampler& sampler, int x, int y, int z, float center,
                              float min_weight) {
  Eigen::Vector3f gradient;
  const int offsets[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  for (int axis = 0; axis < 3; ++axis) {
    const int* d = offsets[axis];
    const TsdfVoxel* plus = sampler.Get(x + d[0], y + d[1], z + d[2]);
    const TsdfVoxel* minus = sampler.Get(x - d[0], y - d[1], z - d[2]);
    const bool has_plus = plus != nullptr && plus->weight > min_weight;
    const bool has_minus = minus != nullptr && minus->weight > min_weight;
    if (has_plus && has_minus) {
      gradient[axis] = 0.5f * (plus->tsdf - minus->tsdf);
    } else if (has_plus) {
      gradient[axis] = plus->tsdf - center;
    } else if (has_minus) {
      gradient[axis] = center - minus->tsdf;
    } else {
      gradient[axis] = 0.0f;
    }
  }
  return gradient;
}

struct BlockMesh {
  std::vector<uint64_t> vertex_keys;
  std::vector<Eigen::Vector3f> positions;
  std::vector<Eigen::Vector3f> normals;
  std::vector<std::array<uint8_t, 3>> colors;
  std::vector<uint32_t> corners;  // local vertex indices, three per triangle
};

void MeshBlock(const TsdfVolume& volume, const TsdfBlock& block, const MeshingOptions& options,
               float voxel_size, internal::KeyIndexMap* local_index, BlockMesh* out) {
  // The block and its 7 neighbours on the positive sides, indexed by (dx + 2 dy + 4 dz).
  std::array<const TsdfBlock*, 8> neighbours;
  for (int n = 0; n < 8; ++n) {
    neighbours[n] = n == 0 ? &block
                           : volume.FindBlock(block.block_index +
                                              Eigen::Vector3i(n & 1, (n >> 1) & 1, (n >> 2) & 1));
  }
  const Eigen::Vector3i base = block.block_index * kBlockSize;
  VoxelSampler sampler(volume);
  local_index->Clear();
  for (int z = 0; z < kBlockSize; ++z) {
    for (int y = 0; y < kBlockSize; ++y) {
      for (int x = 0; x < kBlockSize; ++x) {
        std::array<const TsdfVoxel*, 8> corner_voxels;
        int config = 0;
        bool complete = true;
        for (int c = 0; c < 8 && complete; ++c) {
          const int lx = x + (c & 1), ly = y + ((c >> 1) & 1), lz = z + ((c >> 2) & 1);
          const int n = (lx >> 3) | ((ly >> 3) << 1) | ((lz >> 3) << 2);
          const TsdfBlock* owner = neighbours[n];
          if (owner == nullptr) {
            complete = false;
            break;
          }
          const TsdfVoxel& voxel = owner->voxels[LocalVoxel(lx, ly, lz)];
          if (!(voxel.weight > options.min_weight)) {
            complete = false;
            break;
          }
          corner_voxels[c] = &voxel;
          if (voxel.tsdf < 0.0f) config |= 1 << c;
        }
        if (!complete || config == 0 || config == 255) continue;
        const std::vector<int>& triangles = internal::MarchingCubesTriangles(config);
        bool jump = false;
        for (int e = 0; e < 12 && !jump; ++e) {
          const int a = internal::kCubeEdges[e][0], b = internal::kCubeEdges[e][1];
          const float fa = corner_voxels[a]->tsdf, fb = corner_voxels[b]->tsdf;
          if ((fa < 0.0f) != (fb < 0.0f) && std::abs(fa - fb) > options.max_tsdf_jump) jump = true;
        }
        if (jump) continue;
        uint32_t edge_vertex[12];
        for (int e = 0; e < 12; ++e) {
          const int a = internal::kCubeEdges[e][0], b = internal::kCubeEdges[e][1];
          const TsdfVoxel& va = *corner_voxels[a];
          const TsdfVoxel& vb = *corner_voxels[b];
          if ((va.tsdf < 0.0f) == (vb.tsdf < 0.0f)) continue;
          const int ax = base.x() + x + (a & 1), ay = base.y() + y + ((a >> 1) & 1),
                    az = base.z() + z + ((a >> 2) & 1);
          const int axis = e / 4;
          const uint64_t key = EdgeKey(ax, ay, az, axis);
          const int32_t candidate = static_cast<int32_t>(out->positions.size());
          const int32_t index = local_index->Insert(key, candidate);
          edge_vertex[e] = static_cast<uint32_t>(index);
          if (index != candidate) continue;  // already made by a neighbouring cube of this block
          const float t = va.tsdf / (va.tsdf - vb.tsdf);
          Eigen::Vector3f position(ax, ay, az);
          position[axis] += t;
          out->vertex_keys.push_back(key);
          out->positions.push_back(position * voxel_size);
          if (options.with_colors) {
            out->colors.push_back({static_cast<uint8_t>(va.r + t * (vb.r - va.r) + 0.5f),
                                   static_cast<uint8_t>(va.g + t * (vb.g - va.g) + 0.5f),
                                   static_cast<uint8_t>(va.b + t * (vb.b - va.b) + 0.5f)});
          }
          if (options.compute_normals) {
            const int bx = ax + (axis == 0), by = ay + (axis == 1), bz = az + (axis == 2);
            const Eigen::Vector3f ga = VoxelGradient(sampler, ax, ay, az, va.tsdf, options.min_weight);
            const Eigen::Vector3f gb = VoxelGradient(sampler, bx, by, bz, vb.tsdf, options.min_weight);
            Eigen::Vector3f normal = ga + t * (gb - ga);
            const float norm = normal.norm();
            if (norm > 1e-12f) {
              normal /= norm;
            } else {
              normal = Eigen::Vector3f::Zero();
              normal[axis] = va.tsdf < 0.0f ? 1.0f : -1.0f;  // from inside (a) to outside (b)
            }
            out->normals.push_back(normal);
          }
        }
        for (size_t i = 0; i + 2 < triangles.size(); i += 3) {
          const uint32_t v0 = edge_vertex[triangles[i]], v1 = edge_vertex[triangles[i + 1]],
                         v2 = edge_vertex[triangles[i + 2]];
          out->corners.insert(out->corners.end(), {v0, v1, v2});
        }
      }
    }
  }
}

}  // namespace

TriangleMesh ExtractMesh(const TsdfVolume& volume, const MeshingOptions& options) {
  std::vector<const TsdfBlock*> blocks;
  blocks.reserve(volume.num_blocks());
  volume.ForEachBlock([&](const TsdfBlock& block) { blocks.push_back(&block); });
  const int threads = internal::ResolveThreads(options.threads);
  const float voxel_size = static_cast<float>(volume.options().voxel_size);
  std::vector<BlockMesh> block_meshes(blocks.size());
  std::vector<internal::KeyIndexMap> scratch(threads, internal::KeyIndexMap(1024));
  internal::ParallelFor(static_cast<int>(blocks.size()), threads, 32, [&](int begin, int end, int worker) {
    for (int i = begin; i < end; ++i) {
      MeshBlock(volume, *blocks[i], options, voxel_size, &scratch[worker], &block_meshes[i]);
    }
  });

  // Weld: a grid edge's vertex may have been made by several blocks; keep the first.
  TriangleMesh mesh;
  size_t total_vertices = 0, total_corners = 0;
  for (const BlockMesh& part : block_meshes) {
    total_vertices += part.positions.size();
    total_corners += part.corners.size();
  }
  internal::KeyIndexMap global_index(total_vertices);
  mesh.positions.reserve(total_vertices);
  if (options.compute_normals) mesh.normals.reserve(total_vertices);
  if (options.with_colors) mesh.colors.reserve(total_vertices);
  mesh.triangles.reserve(total_corners / 3);
  std::vector<uint32_t> remap;
  for (const BlockMesh& part : block_meshes) {
    remap.resize(part.positions.size());
    for (size_t v = 0; v < part.positions.size(); ++v) {
      const int32_t candidate = static_cast<int32_t>(mesh.positions.size());
      const int32_t index = global_index.Insert(part.vertex_keys[v], candidate);
      remap[v] = static_cast<uint32_t>(index);
      if (index != candidate) continue;
      mesh.positions.push_back(part.positions[v]);
      if (options.compute_normals) mesh.normals.push_back(part.normals[v]);
      if (options.with_colors) mesh.colors.push_back(part.colors[v]);
    }
    for (size_t c = 0; c + 2 < part.corners.size(); c += 3) {
      const std::array<uint32_t, 3> triangle = {remap[part.corners[c]], remap[part.corners[c + 1]],
                                                remap[part.corners[c + 2]]};
      if (triangle[0] == triangle[1] || triangle[1] == triangle[2] || triangle[0] == triangle[2]) continue;
      mesh.triangles.push_back(triangle);
    }
  }
  return mesh;
}

}  // namespace rgbd

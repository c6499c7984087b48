#include "worker/meshing/vertex_clustering.h"

#include <algorithm>
#include <cmath>
#include <unordered_map>
#include <unordered_set>

namespace rgbd {
namespace {

// A grid cell's integer coordinates packed into one key (21 bits each: +-1e6 cells, 30 km at 3 cm).
uint64_t CellKey(const Eigen::Vector3f& position, float inv_cell) {
  const auto coordinate = [&](float x) {
    return static_cast<uint64_t>(static_cast<int64_t>(std::floor(x * inv_cell)) + (1 << 20)) & 0x1fffff;
  };
  return coordinate(position.x()) | coordinate(position.y()) << 21 | coordinate(position.z()) << 42;
}

// A triangle's cluster indices rotated so that the smallest comes first (same orientation), so
// that one triangle reached from several fine triangles is kept once.
std::array<uint32_t, 3> Canonical(std::array<uint32_t, 3> t) {
  const int first = static_cast<int>(std::min_element(t.begin(), t.end()) - t.begin());
  std::rotate(t.begin(), t.begin() + first, t.end());
  return t;
}

struct TriangleHash {
  size_t operator()(const std::array<uint32_t, 3>& t) const {
    return (static_cast<size_t>(t[0]) * 73856093u) ^ (static_cast<size_t>(t[1]) * 19349663u) ^
           (static_cast<size_t>(t[2]) * 83492791u);
  }
};

}  // namespace

TriangleMesh ClusterVertices(const TriangleMesh& mesh, float cell_size) {
  if (!(cell_size > 0.0f)) return mesh;
  const float inv_cell = 1.0f / cell_size;
  std::unordered_map<uint64_t, uint32_t> cluster_of_cell;
  cluster_of_cell.reserve(mesh.num_vertices() / 4 + 16);
  std::vector<uint32_t> cluster(mesh.num_vertices());
  std::vector<Eigen::Vector3d> position_sum;
  std::vector<Eigen::Vector3d> normal_sum;
  std::vector<std::array<double, 3>> color_sum;
  std::vector<int> count;
  for (size_t v = 0; v < mesh.num_vertices(); ++v) {
    const auto [it, inserted] =
        cluster_of_cell.try_emplace(CellKey(mesh.positions[v], inv_cell), static_cast<uint32_t>(count.size()));
    if (inserted) {
      position_sum.emplace_back(Eigen::Vector3d::Zero());
      if (mesh.has_normals()) normal_sum.emplace_back(Eigen::Vector3d::Zero());
      if (mesh.has_colors()) color_sum.push_back({0.0, 0.0, 0.0});
      count.push_back(0);
    }
    const uint32_t c = it->second;
    cluster[v] = c;
    position_sum[c] += mesh.positions[v].cast<double>();
    if (mesh.has_normals()) normal_sum[c] += mesh.normals[v].cast<double>();
    if (mesh.has_colors()) {
      for (int k = 0; k < 3; ++k) color_sum[c][k] += mesh.colors[v][k];
    }
    ++count[c];
  }

  TriangleMesh out;
  const size_t clusters = count.size();
  out.positions.resize(clusters);
  if (mesh.has_normals()) out.normals.resize(clusters);
  if (mesh.has_colors()) out.colors.resize(clusters);
  for (size_t c = 0; c < clusters; ++c) {
    out.positions[c] = (position_sum[c] / count[c]).cast<float>();
    if (mesh.has_normals()) {
      const double norm = normal_sum[c].norm();
      out.normals[c] = norm > 0.0 ? Eigen::Vector3f((normal_sum[c] / norm).cast<float>()) : Eigen::Vector3f::UnitZ();
    }
    if (mesh.has_colors()) {
      for (int k = 0; k < 3; ++k) out.colors[c][k] = static_cast<uint8_t>(std::lround(color_sum[c][k] / count[c]));
    }
  }
  std::unordered_set<std::array<uint32_t, 3>, TriangleHash> seen;
  seen.reserve(mesh.num_triangles() / 4 + 16);
  for (const auto& t : mesh.triangles) {
    const std::array<uint32_t, 3> clustered = {cluster[t[0]], cluster[t[1]], cluster[t[2]]};
    if (clustered[0] == clustered[1] || clustered[1] == clustered[2] || clustered[0] == clustered[2]) continue;
    const std::array<uint32_t, 3> key = Canonical(clustered);
    if (seen.insert(key).second) out.triangles.push_back(key);
  }
  RemoveUnreferencedVertices(&out);
  return out;
}

}  // namespace rgbd

#include "worker/meshing/triangle_mesh.h"

#include <limits>

namespace rgbd {

bool TriangleMesh::IsValid(std::string* why) const {
  auto fail = [why](const std::string& reason) {
    if (why != nullptr) *why = reason;
    return false;
  };
  if (!normals.empty() && normals.size() != positions.size()) return fail("normals size mismatch");
  if (!colors.empty() && colors.size() != positions.size()) return fail("colors size mismatch");
  for (const auto& triangle : triangles) {
    for (const uint32_t index : triangle) {
      if (index >= positions.size()) return fail("triangle index out of range");
    }
  }
  if (why != nullptr) why->clear();
  return true;
}

Eigen::Vector3f TriangleMesh::BoundsMin() const {
  if (positions.empty()) return Eigen::Vector3f::Zero();
  Eigen::Vector3f bound = Eigen::Vector3f::Constant(std::numeric_limits<float>::infinity());
  for (const auto& p : positions) bound = bound.cwiseMin(p);
  return bound;
}

Eigen::Vector3f TriangleMesh::BoundsMax() const {
  if (positions.empty()) return Eigen::Vector3f::Zero();
  Eigen::Vector3f bound = Eigen::Vector3f::Constant(-std::numeric_limits<float>::infinity());
  for (const auto& p : positions) bound = bound.cwiseMax(p);
  return bound;
}

size_t RemoveUnreferencedVertices(TriangleMesh* mesh) {
  constexpr uint32_t kUnused = std::numeric_limits<uint32_t>::max();
  std::vector<uint32_t> remap(mesh->positions.size(), kUnused);
  for (const auto& triangle : mesh->triangles) {
    for (const uint32_t index : triangle) remap[index] = 0;
  }
  uint32_t next = 0;
  for (size_t i = 0; i < remap.size(); ++i) {
    if (remap[i] == kUnused) continue;
    remap[i] = next;
    mesh->positions[next] = mesh->positions[i];
    if (mesh->has_normals()) mesh->normals[next] = mesh->normals[i];
    if (mesh->has_colors()) mesh->colors[next] = mesh->colors[i];
    ++next;
  }
  const size_t removed = mesh->positions.size() - next;
  mesh->positions.resize(next);
  if (mesh->has_normals()) mesh->normals.resize(next);
  if (mesh->has_colors()) mesh->colors.resize(next);
  for (auto& triangle : mesh->triangles) {
    for (uint32_t& index : triangle) index = remap[index];
  }
  return removed;
}

}  // namespace rgbd

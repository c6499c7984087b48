#include "worker/meshing/mesh_cleanup.h"

#include <algorithm>
#include <numeric>
#include <sstream>
#include <vector>

namespace rgbd {
namespace {

uint32_t FindRoot(std::vector<uint32_t>& parent, uint32_t v) {
  while (parent[v] != v) {
    parent[v] = parent[parent[v]];
    v = parent[v];
  }
  return v;
}

}  // namespace

bool ComponentOptions::Check(std::string* why) const {
  std::ostringstream error;
  if (!(min_share_of_largest >= 0.0 && min_share_of_largest <= 1.0)) {
    error << "min_share_of_largest must be in [0, 1]; ";
  }
  if (why != nullptr) *why = error.str();
  return error.str().empty();
}

ComponentReport RemoveSmallComponents(TriangleMesh* mesh, const ComponentOptions& options) {
  ComponentReport report;
  const size_t n = mesh->num_vertices();
  std::vector<uint32_t> parent(n);
  std::iota(parent.begin(), parent.end(), 0u);
  for (const auto& triangle : mesh->triangles) {
    const uint32_t r0 = FindRoot(parent, triangle[0]);
    for (int k = 1; k < 3; ++k) {
      const uint32_t r = FindRoot(parent, triangle[k]);
      if (r != r0) parent[r] = r0;
    }
  }
  std::vector<uint32_t> triangles_per_root(n, 0);
  for (const auto& triangle : mesh->triangles) ++triangles_per_root[FindRoot(parent, triangle[0])];
  uint32_t largest = 0;
  for (size_t v = 0; v < n; ++v) {
    if (triangles_per_root[v] > 0) ++report.components;
    largest = std::max(largest, triangles_per_root[v]);
  }
  const double threshold = std::max(static_cast<double>(options.min_triangles),
                                    options.min_share_of_largest * largest);
  std::vector<uint8_t> removed_root(n, 0);
  for (size_t v = 0; v < n; ++v) {
    if (triangles_per_root[v] > 0 && triangles_per_root[v] < threshold) {
      removed_root[v] = 1;
      ++report.removed_components;
    }
  }
  size_t kept = 0;
  for (size_t t = 0; t < mesh->triangles.size(); ++t) {
    if (removed_root[FindRoot(parent, mesh->triangles[t][0])]) continue;
    mesh->triangles[kept++] = mesh->triangles[t];
  }
  report.removed_triangles = mesh->triangles.size() - kept;
  mesh->triangles.resize(kept);
  report.removed_vertices = RemoveUnreferencedVertices(mesh);
  return report;
}

}  // namespace rgbd

// Removal of small disconnected pieces of a mesh (the floating fragments a TSDF grows from depth
// noise and outliers). Components are sets of triangles connected through shared vertices, which
// needs a welded mesh (ExtractMesh's output is).
#pragma once

#include <cstddef>
#include <string>

#include "worker/meshing/triangle_mesh.h"

namespace rgbd {

struct ComponentOptions {
  // Components with fewer triangles than this are removed.
  size_t min_triangles = 100;
  // ... and so are components with fewer triangles than this share of the largest one (0 = off).
  double min_share_of_largest = 0.0;
  bool Check(std::string* why) const;
};

struct ComponentReport {
  size_t components = 0;          // before removal
  size_t removed_components = 0;
  size_t removed_triangles = 0;
  size_t removed_vertices = 0;
};

ComponentReport RemoveSmallComponents(TriangleMesh* mesh, const ComponentOptions& options = {});

}  // namespace rgbd

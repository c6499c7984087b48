// Quadric-error mesh simplification (Garland & Heckbert 1997): repeated edge
// collapses, cheapest first, where a vertex's cost is the sum of squared
// distances to the planes of the original triangles merged into it (its
// quadric, K_p = p p^T for the plane p = (n, d)).
//
// Because the cost is a sum of squared plane distances, sqrt(cost) bounds the
// distance from the new vertex to every one of those planes; collapses stop
// once the cheapest one would exceed `max_error`, so planar regions (costs ~0)
// shrink to few large triangles while curved ones keep the density the bound
// needs. Open boundaries get constraint planes (perpendicular to the face
// through each boundary edge), so they neither shrink nor move by more than the
// bound either. Collapses that would make the mesh non-manifold (link
// condition), pinch two boundaries together, or turn a triangle's normal by
// more than `max_normal_change_deg` are skipped. Colours and normals of a
// collapsed pair are interpolated at the new position.
#pragma once

#include <cstddef>
#include <string>

#include "worker/meshing/triangle_mesh.h"

namespace rgbd {

struct DecimationOptions {
  double max_error = 0.005;             // metres: bound on the distance to the original planes
  size_t target_triangles = 0;          // also stop when this few triangles remain (0 = no target)
  bool preserve_boundary = true;        // add the boundary constraint planes
  double max_normal_change_deg = 45.0;  // reject collapses that turn a face normal more
  // Threads (0 = the cores). Meshes of at least 2 * min_triangles_per_part
  // triangles are cut into up to `threads` slabs decimated in parallel, their
  // shared vertices kept fixed (decimate.cc).
  int threads = 1;
  size_t min_triangles_per_part = 100000;
  bool Check(std::string* why) const;
};

struct DecimationReport {
  size_t vertices_before = 0, triangles_before = 0;
  size_t vertices_after = 0, triangles_after = 0;
  size_t collapses = 0;
  double max_collapse_error = 0.0;  // metres, sqrt of the largest accepted quadric cost
};

DecimationReport Decimate(TriangleMesh* mesh, const DecimationOptions& options = {});

}  // namespace rgbd

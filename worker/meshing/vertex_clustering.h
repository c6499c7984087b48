// Vertex clustering (Rossignac & Borrel 1993): every vertex moves to the mean of the vertices in
// its cell of a regular grid, and triangles whose corners fall into fewer than three cells vanish.
// Linear time and no priority queue, so it is the simplification for live previews, where a coarse
// model every few seconds matters more than the error bound quadric decimation (decimate.h) keeps.
#pragma once

#include "worker/meshing/triangle_mesh.h"

namespace rgbd {

// The clustered mesh of `mesh` on a grid of `cell_size` metres: one vertex per occupied cell (mean
// position, colour and renormalised normal), each surviving triangle once. A cell_size <= 0 returns
// the mesh unchanged.
TriangleMesh ClusterVertices(const TriangleMesh& mesh, float cell_size);

}  // namespace rgbd

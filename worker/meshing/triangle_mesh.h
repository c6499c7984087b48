// A plain indexed triangle mesh: what marching cubes produces, the cleanup and decimation steps
// transform, and the PLY / Draco writers store.
//
// Positions are world metres (float), normals unit vectors in the same frame, colours 8-bit RGB.
// Triangles index the vertex arrays; a triangle (a, b, c) is counter-clockwise seen from the side
// its normal (b - a) x (c - a) points to, which for meshes from a TSDF is the observed free space.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace rgbd {

struct TriangleMesh {
  std::vector<Eigen::Vector3f> positions;            // metres
  std::vector<Eigen::Vector3f> normals;              // empty or one per vertex, unit length
  std::vector<std::array<uint8_t, 3>> colors;        // empty or one per vertex, R, G, B
  std::vector<std::array<uint32_t, 3>> triangles;    // vertex indices

  size_t num_vertices() const { return positions.size(); }
  size_t num_triangles() const { return triangles.size(); }
  bool has_normals() const { return !normals.empty(); }
  bool has_colors() const { return !colors.empty(); }
  bool empty() const { return positions.empty(); }

  // True when the attribute arrays match the positions and every index is in range; otherwise
  // false with the reason in *why (may be null).
  bool IsValid(std::string* why = nullptr) const;
  // Axis-aligned bounds of the positions (min, max); zero for an empty mesh.
  Eigen::Vector3f BoundsMin() const;
  Eigen::Vector3f BoundsMax() const;
};

// Drops vertices no triangle references and renumbers the triangles; returns how many went.
size_t RemoveUnreferencedVertices(TriangleMesh* mesh);

}  // namespace rgbd

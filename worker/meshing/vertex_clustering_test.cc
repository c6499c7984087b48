#include "worker/meshing/vertex_clustering.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>

namespace rgbd {
namespace {

// A flat grid of n x n quads, 1 cm apart, in the plane z = 1, coloured by x.
TriangleMesh FineGrid(int n) {
  TriangleMesh mesh;
  for (int y = 0; y <= n; ++y) {
    for (int x = 0; x <= n; ++x) {
      mesh.positions.emplace_back(0.01f * x, 0.01f * y, 1.0f);
      mesh.normals.emplace_back(0.0f, 0.0f, 1.0f);
      mesh.colors.push_back({static_cast<uint8_t>(2 * x), 100, 50});
    }
  }
  const auto index = [n](int x, int y) { return static_cast<uint32_t>(y * (n + 1) + x); };
  for (int y = 0; y < n; ++y) {
    for (int x = 0; x < n; ++x) {
      mesh.triangles.push_back({index(x, y), index(x + 1, y), index(x + 1, y + 1)});
      mesh.triangles.push_back({index(x, y), index(x + 1, y + 1), index(x, y + 1)});
    }
  }
  return mesh;
}

TEST(VertexClusteringTest, CoarsensAPlaneAndKeepsItOnThePlane) {
  const TriangleMesh fine = FineGrid(60);
  const TriangleMesh coarse = ClusterVertices(fine, 0.05f);
  ASSERT_TRUE(coarse.IsValid());
  EXPECT_LT(coarse.num_vertices(), fine.num_vertices() / 10);
  EXPECT_GT(coarse.num_triangles(), 50u);
  for (size_t v = 0; v < coarse.num_vertices(); ++v) {
    EXPECT_NEAR(coarse.positions[v].z(), 1.0f, 1e-6f);
    EXPECT_NEAR(coarse.normals[v].z(), 1.0f, 1e-6f);
    // The colour is the mean of its cell's vertices, so it follows x within one cell's spread.
    EXPECT_NEAR(coarse.colors[v][0], 200.0f * coarse.positions[v].x(), 1.0f);
  }
  // The orientation survives: every normal (b - a) x (c - a) still points to +z.
  for (const auto& t : coarse.triangles) {
    const Eigen::Vector3f n =
        (coarse.positions[t[1]] - coarse.positions[t[0]]).cross(coarse.positions[t[2]] - coarse.positions[t[0]]);
    EXPECT_GT(n.z(), 0.0f);
  }
}

TEST(VertexClusteringTest, NoCellSizeReturnsTheMesh) {
  const TriangleMesh fine = FineGrid(4);
  const TriangleMesh same = ClusterVertices(fine, 0.0f);
  EXPECT_EQ(same.num_vertices(), fine.num_vertices());
  EXPECT_EQ(same.num_triangles(), fine.num_triangles());
}

TEST(VertexClusteringTest, EverythingInOneCellLeavesNoTriangle) {
  const TriangleMesh fine = FineGrid(4);
  const TriangleMesh collapsed = ClusterVertices(fine, 10.0f);
  EXPECT_EQ(collapsed.num_triangles(), 0u);
  EXPECT_TRUE(collapsed.IsValid());
}

}  // namespace
}  // namespace rgbd

#include "worker/meshing/mesh_cleanup.h"

#include <gtest/gtest.h>

#include "worker/meshing/internal/mesh_testing.h"
#include "worker/meshing/marching_cubes.h"

namespace rgbd {
namespace {

// Two spheres of very different size in one mesh: two components.
TriangleMesh TwoSpheres(size_t* small_triangles) {
  TriangleMesh big = ExtractMesh(internal::SphereVolume(Eigen::Vector3d::Zero(), 0.3, 0.01, 0.04));
  const TriangleMesh small =
      ExtractMesh(internal::SphereVolume(Eigen::Vector3d(1.0, 0.0, 0.0), 0.05, 0.01, 0.04));
  *small_triangles = small.num_triangles();
  const uint32_t offset = static_cast<uint32_t>(big.num_vertices());
  big.positions.insert(big.positions.end(), small.positions.begin(), small.positions.end());
  big.normals.insert(big.normals.end(), small.normals.begin(), small.normals.end());
  big.colors.insert(big.colors.end(), small.colors.begin(), small.colors.end());
  for (auto t : small.triangles) {
    for (uint32_t& v : t) v += offset;
    big.triangles.push_back(t);
  }
  return big;
}

TEST(MeshCleanupTest, RemovesComponentsBelowTheTriangleCount) {
  size_t small_triangles = 0;
  TriangleMesh mesh = TwoSpheres(&small_triangles);
  const size_t before = mesh.num_triangles();
  ComponentOptions options;
  options.min_triangles = small_triangles + 1;
  const ComponentReport report = RemoveSmallComponents(&mesh, options);
  EXPECT_EQ(report.components, 2u);
  EXPECT_EQ(report.removed_components, 1u);
  EXPECT_EQ(report.removed_triangles, small_triangles);
  EXPECT_EQ(mesh.num_triangles(), before - small_triangles);
  EXPECT_GT(report.removed_vertices, 0u);
  std::string why;
  EXPECT_TRUE(mesh.IsValid(&why)) << why;
  // Every remaining vertex belongs to the big sphere.
  for (const auto& p : mesh.positions) EXPECT_LT(p.norm(), 0.35f);
}

TEST(MeshCleanupTest, RemovesComponentsBelowAShareOfTheLargest) {
  size_t small_triangles = 0;
  TriangleMesh mesh = TwoSpheres(&small_triangles);
  ComponentOptions options;
  options.min_triangles = 0;
  options.min_share_of_largest = 0.1;
  EXPECT_EQ(RemoveSmallComponents(&mesh, options).removed_components, 1u);
  // Nothing left to remove; and a threshold below the small sphere keeps both.
  EXPECT_EQ(RemoveSmallComponents(&mesh, options).removed_components, 0u);
  TriangleMesh both = TwoSpheres(&small_triangles);
  options.min_share_of_largest = 0.0;
  options.min_triangles = small_triangles;
  EXPECT_EQ(RemoveSmallComponents(&both, options).removed_components, 0u);
}

TEST(MeshCleanupTest, RemoveUnreferencedVerticesRenumbers) {
  TriangleMesh mesh;
  mesh.positions = {Eigen::Vector3f(0, 0, 0), Eigen::Vector3f(9, 9, 9), Eigen::Vector3f(1, 0, 0),
                    Eigen::Vector3f(0, 1, 0)};
  mesh.colors = {{1, 1, 1}, {2, 2, 2}, {3, 3, 3}, {4, 4, 4}};
  mesh.triangles = {{0, 2, 3}};
  EXPECT_EQ(RemoveUnreferencedVertices(&mesh), 1u);
  ASSERT_EQ(mesh.num_vertices(), 3u);
  EXPECT_EQ(mesh.triangles[0], (std::array<uint32_t, 3>{0, 1, 2}));
  EXPECT_EQ(mesh.colors[1][0], 3);
  EXPECT_TRUE(mesh.IsValid());
}

TEST(ComponentOptionsTest, Check) {
  ComponentOptions options;
  std::string why;
  EXPECT_TRUE(options.Check(&why));
  options.min_share_of_largest = 1.5;
  EXPECT_FALSE(options.Check(&why));
}

}  // namespace
}  // namespace rgbd

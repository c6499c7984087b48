#include "worker/meshing/marching_cubes.h"

#include <cmath>
#include <map>
#include <set>

#include <gtest/gtest.h>

#include "worker/fusion/internal/analytic_depth.h"
#include "worker/meshing/internal/mesh_testing.h"

namespace rgbd {
namespace {

using internal::AnalyticScene;
using internal::LookAt;

TEST(MarchingCubesTableTest, EveryCaseUsesExactlyItsCrossingEdges) {
  EXPECT_TRUE(internal::MarchingCubesTriangles(0).empty());
  EXPECT_TRUE(internal::MarchingCubesTriangles(255).empty());
  for (int config = 1; config < 255; ++config) {
    const std::vector<int>& triangles = internal::MarchingCubesTriangles(config);
    ASSERT_EQ(triangles.size() % 3, 0u);
    std::set<int> crossing, used;
    for (int e = 0; e < 12; ++e) {
      const int a = internal::kCubeEdges[e][0], b = internal::kCubeEdges[e][1];
      if (((config >> a) & 1) != ((config >> b) & 1)) crossing.insert(e);
    }
    for (const int e : triangles) used.insert(e);
    EXPECT_EQ(used, crossing) << "config " << config;
  }
  // One inside corner: one triangle; a face's 4 corners inside: a quad of two triangles.
  EXPECT_EQ(internal::MarchingCubesTriangles(1).size(), 3u);
  EXPECT_EQ(internal::MarchingCubesTriangles(0x0f).size(), 6u);
}

TEST(MarchingCubesTest, AnalyticSphereIsClosedAccurateAndOutwardFacing) {
  const Eigen::Vector3d center(0.013, -0.021, 0.007);
  const double radius = 0.25;
  TsdfVolume volume = internal::SphereVolume(center, radius, 0.01, 0.04);
  const TriangleMesh mesh = ExtractMesh(volume);
  std::string why;
  ASSERT_TRUE(mesh.IsValid(&why)) << why;
  ASSERT_TRUE(mesh.has_normals());
  ASSERT_TRUE(mesh.has_colors());
  EXPECT_GT(mesh.num_triangles(), 5000u);
  // On the surface: linear interpolation of an exact SDF errs by far less than a voxel.
  double max_distance = 0.0, max_angle = 0.0;
  for (size_t v = 0; v < mesh.num_vertices(); ++v) {
    const Eigen::Vector3d p = mesh.positions[v].cast<double>();
    max_distance = std::max(max_distance, std::abs((p - center).norm() - radius));
    const Eigen::Vector3d radial = (p - center).normalized();
    max_angle = std::max(max_angle, std::acos(std::clamp(radial.dot(mesh.normals[v].cast<double>()), -1.0, 1.0)));
  }
  EXPECT_LT(max_distance, 0.05 * 0.01);
  EXPECT_LT(max_angle * 180.0 / M_PI, 1.0);
  // Triangles face outwards (counter-clockwise seen from outside).
  for (const auto& t : mesh.triangles) {
    const Eigen::Vector3d a = mesh.positions[t[0]].cast<double>(), b = mesh.positions[t[1]].cast<double>(),
                          c = mesh.positions[t[2]].cast<double>();
    const Eigen::Vector3d n = (b - a).cross(c - a);
    if (n.norm() < 1e-10) continue;
    EXPECT_GT(n.dot((a + b + c) / 3.0 - center), 0.0);
  }
  // Welded and watertight: every edge has exactly two triangles, no duplicate vertices, and the
  // Euler characteristic of a sphere.
  const internal::MeshTopology topology = internal::AnalyseTopology(mesh);
  EXPECT_EQ(topology.boundary_edges, 0u);
  EXPECT_EQ(topology.non_manifold_edges, 0u);
  EXPECT_EQ(topology.inconsistent_edges, 0u);
  EXPECT_EQ(topology.duplicate_positions, 0u);
  EXPECT_EQ(topology.euler_characteristic, 2);
  EXPECT_EQ(topology.components, 1u);
}

TEST(MarchingCubesTest, MeshOfFusedPlaneAndBoxIsWithinHalfAVoxel) {
  // A floor plane with a box standing on it, fused from depth images of several views.
  AnalyticScene scene;
  scene.planes.push_back({Eigen::Vector3d(0, 0, 1), 0.0});
  scene.boxes.push_back({Eigen::Vector3d(-0.2, -0.15, -0.1), Eigen::Vector3d(0.2, 0.15, 0.3)});
  PinholeCamera camera;
  camera.width = 320;
  camera.height = 240;
  camera.fx = camera.fy = 262.5;
  camera.cx = 159.5;
  camera.cy = 119.5;
  TsdfOptions options;
  options.voxel_size = 0.01;
  options.truncation = 0.04;
  options.threads = 2;
  TsdfVolume volume(options);
  for (int i = 0; i < 10; ++i) {
    const double angle = 2.0 * M_PI * i / 10.0;
    const Rigid3d view = LookAt(Eigen::Vector3d(1.1 * std::cos(angle), 1.1 * std::sin(angle), 0.9),
                                Eigen::Vector3d(0, 0, 0.05));
    volume.Integrate(scene.RenderDepth(camera, view, 3.0), cv::Mat(), camera, view);
  }
  const TriangleMesh mesh = ExtractMesh(volume);
  ASSERT_GT(mesh.num_triangles(), 10000u);
  // Vertices away from the box's edges (where a projective TSDF rounds convex corners off) lie
  // within half a voxel of the true surface; all vertices lie within two voxels.
  const double voxel = options.voxel_size;
  size_t near_edges = 0, checked = 0;
  double max_face = 0.0, max_all = 0.0;
  const AnalyticScene::Box& box = scene.boxes[0];
  for (const Eigen::Vector3f& position : mesh.positions) {
    const Eigen::Vector3d p = position.cast<double>();
    const double distance = scene.Distance(p);
    max_all = std::max(max_all, distance);
    // Distance to the nearest box edge line segment region: count the box coordinates that are
    // within 3 voxels of a face; two or more means near an edge (the floor counts as a face too).
    int close_faces = 0;
    for (int axis = 0; axis < 3; ++axis) {
      if (std::abs(p[axis] - box.min_corner[axis]) < 3 * voxel || std::abs(p[axis] - box.max_corner[axis]) < 3 * voxel) {
        ++close_faces;
      }
    }
    const bool inside_footprint = p.x() > box.min_corner.x() - 3 * voxel && p.x() < box.max_corner.x() + 3 * voxel &&
                                  p.y() > box.min_corner.y() - 3 * voxel && p.y() < box.max_corner.y() + 3 * voxel;
    if (inside_footprint && (close_faces >= 2 || std::abs(p.z()) < 3 * voxel)) {
      ++near_edges;
      continue;
    }
    ++checked;
    max_face = std::max(max_face, distance);
  }
  EXPECT_GT(checked, 10 * near_edges);
  EXPECT_LT(max_face, 0.5 * voxel);
  EXPECT_LT(max_all, 2.0 * voxel);
}

TEST(MarchingCubesTest, ColoursAreInterpolated) {
  TsdfVolume volume = internal::SphereVolume(Eigen::Vector3d::Zero(), 0.2, 0.01, 0.04,
                                             /*color_rgb=*/{40, 120, 220});
  const TriangleMesh mesh = ExtractMesh(volume);
  ASSERT_TRUE(mesh.has_colors());
  for (const auto& color : mesh.colors) {
    EXPECT_EQ(color[0], 40);
    EXPECT_EQ(color[1], 120);
    EXPECT_EQ(color[2], 220);
  }
  MeshingOptions no_attributes;
  no_attributes.with_colors = false;
  no_attributes.compute_normals = false;
  const TriangleMesh bare = ExtractMesh(volume, no_attributes);
  EXPECT_FALSE(bare.has_colors());
  EXPECT_FALSE(bare.has_normals());
  EXPECT_EQ(bare.num_triangles(), mesh.num_triangles());
}

TEST(MarchingCubesTest, UnobservedVoxelsMakeNoSurface) {
  TsdfOptions options;
  TsdfVolume volume(options);
  EXPECT_EQ(ExtractMesh(volume).num_triangles(), 0u);
  // A block with a sign change but weight 0 everywhere produces nothing.
  TsdfBlock& block = volume.AllocateBlock(Eigen::Vector3i(0, 0, 0));
  for (int i = 0; i < kBlockVoxels; ++i) block.voxels[i].tsdf = (i % 8) < 4 ? -0.5f : 0.5f;
  EXPECT_EQ(ExtractMesh(volume).num_triangles(), 0u);
  for (auto& voxel : block.voxels) voxel.weight = 1.0f;
  EXPECT_GT(ExtractMesh(volume).num_triangles(), 0u);
}

TEST(MeshingOptionsTest, Check) {
  std::string why;
  EXPECT_TRUE(MeshingOptions{}.Check(&why)) << why;
  MeshingOptions bad;
  bad.max_tsdf_jump = 0.0f;
  EXPECT_FALSE(bad.Check(&why));
}

}  // namespace
}  // namespace rgbd

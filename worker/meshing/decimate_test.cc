#include "worker/meshing/decimate.h"

#include <gtest/gtest.h>

#include "worker/fusion/internal/analytic_depth.h"
#include "worker/meshing/internal/mesh_testing.h"
#include "worker/meshing/marching_cubes.h"

namespace rgbd {
namespace {

// Largest distance from the decimated surface (its vertices, edge midpoints and
// triangle centroids) to the analytic sphere.
double MaxDistanceToSphere(const TriangleMesh& mesh, const Eigen::Vector3d& center, double radius) {
  double worst = 0.0;
  auto check = [&](const Eigen::Vector3d& p) { worst = std::max(worst, std::abs((p - center).norm() - radius)); };
  for (const auto& t : mesh.triangles) {
    const Eigen::Vector3d a = mesh.positions[t[0]].cast<double>(), b = mesh.positions[t[1]].cast<double>(),
                          c = mesh.positions[t[2]].cast<double>();
    check(a);
    check(0.5 * (a + b));
    check(0.5 * (b + c));
    check(0.5 * (a + c));
    check((a + b + c) / 3.0);
  }
  return worst;
}

TEST(DecimateTest, SphereKeepsItsErrorBelowTheBound) {
  const Eigen::Vector3d center(0.0, 0.0, 0.0);
  const double radius = 0.3;
  TriangleMesh mesh = ExtractMesh(internal::SphereVolume(center, radius, 0.01, 0.04));
  const double original_error = MaxDistanceToSphere(mesh, center, radius);
  for (const double bound : {0.001, 0.005}) {
    TriangleMesh decimated = mesh;
    DecimationOptions options;
    options.max_error = bound;
    const DecimationReport report = Decimate(&decimated, options);
    EXPECT_EQ(report.triangles_before, mesh.num_triangles());
    EXPECT_EQ(report.triangles_after, decimated.num_triangles());
    EXPECT_LT(decimated.num_triangles(), mesh.num_triangles() / 2) << bound;
    EXPECT_LE(report.max_collapse_error, bound + 1e-12);
    // The bound is on plane distances; on the curved sphere the surface between
    // the vertices stays within it too (plus the marching-cubes error it
    // started with).
    EXPECT_LT(MaxDistanceToSphere(decimated, center, radius), bound + original_error) << bound;
    // Still a closed, consistently oriented sphere.
    const internal::MeshTopology topology = internal::AnalyseTopology(decimated);
    EXPECT_EQ(topology.boundary_edges, 0u);
    EXPECT_EQ(topology.non_manifold_edges, 0u);
    EXPECT_EQ(topology.inconsistent_edges, 0u);
    EXPECT_EQ(topology.euler_characteristic, 2);
    std::string why;
    EXPECT_TRUE(decimated.IsValid(&why)) << why;
    EXPECT_EQ(decimated.normals.size(), decimated.num_vertices());
  }
}

TEST(DecimateTest, PlaneCollapsesToFewTrianglesAndKeepsItsBoundary) {
  // A fused planar patch (open mesh with a boundary), seen head-on.
  internal::AnalyticScene scene;
  scene.planes.push_back({Eigen::Vector3d(0.0, 0.0, 1.0), 0.0});
  PinholeCamera camera;
  camera.width = 160;
  camera.height = 120;
  camera.fx = camera.fy = 131.25;
  camera.cx = 79.5;
  camera.cy = 59.5;
  TsdfOptions tsdf;
  tsdf.threads = 2;
  TsdfVolume volume(tsdf);
  const Rigid3d view = internal::LookAt(Eigen::Vector3d(0.013, 0.021, 1.0), Eigen::Vector3d(0.013, 0.021, 0.0),
                                        Eigen::Vector3d(0, 1, 0));
  volume.Integrate(scene.RenderDepth(camera, view), cv::Mat(), camera, view);
  TriangleMesh mesh = ExtractMesh(volume);
  ASSERT_GT(mesh.num_triangles(), 10000u);
  const Eigen::Vector3f lo = mesh.BoundsMin(), hi = mesh.BoundsMax();
  DecimationOptions options;
  options.max_error = 0.005;  // half a voxel
  const DecimationReport report = Decimate(&mesh, options);
  EXPECT_LT(mesh.num_triangles(), report.triangles_before / 20);
  for (const auto& p : mesh.positions) EXPECT_LT(std::abs(p.z()), 0.005f + 1e-4f);
  // The outline keeps its extent within the bound.
  EXPECT_NEAR(mesh.BoundsMin().x(), lo.x(), 0.005);
  EXPECT_NEAR(mesh.BoundsMax().x(), hi.x(), 0.005);
  EXPECT_NEAR(mesh.BoundsMin().y(), lo.y(), 0.005);
  EXPECT_NEAR(mesh.BoundsMax().y(), hi.y(), 0.005);
  const internal::MeshTopology topology = internal::AnalyseTopology(mesh);
  EXPECT_EQ(topology.non_manifold_edges, 0u);
  EXPECT_EQ(topology.inconsistent_edges, 0u);
  EXPECT_EQ(topology.components, 1u);
}

TEST(DecimateTest, ZeroBoundOnlyRemovesExactlyCoplanarDetail) {
  TriangleMesh mesh = ExtractMesh(internal::SphereVolume(Eigen::Vector3d::Zero(), 0.2, 0.01, 0.04));
  const size_t before = mesh.num_triangles();
  DecimationOptions options;
  options.max_error = 0.0;
  options.target_triangles = 0;
  Decimate(&mesh, options);
  // A sphere has (almost) no coplanar neighbourhoods: nearly everything stays.
  EXPECT_GT(mesh.num_triangles(), before * 9 / 10);
  options.max_error = 1.0;
  options.target_triangles = before / 4;
  Decimate(&mesh, options);
  EXPECT_LE(mesh.num_triangles(), before / 4 + 2);
}

// The parallel path (slabs with their shared vertices locked) keeps every
// guarantee of the serial one: the bound, a closed manifold sphere (no cracks
// along the cuts), attributes per vertex; it removes nearly as much.
TEST(DecimateTest, InPartsKeepsTheSphereClosedAndTheBound) {
  const Eigen::Vector3d center(0.0, 0.0, 0.0);
  const double radius = 0.3;
  const TriangleMesh mesh = ExtractMesh(internal::SphereVolume(center, radius, 0.01, 0.04));
  const double original_error = MaxDistanceToSphere(mesh, center, radius);
  DecimationOptions options;
  options.max_error = 0.005;
  TriangleMesh serial = mesh;
  const DecimationReport serial_report = Decimate(&serial, options);
  for (const int threads : {2, 3}) {
    TriangleMesh parallel = mesh;
    options.threads = threads;
    options.min_triangles_per_part = mesh.num_triangles() / threads;
    const DecimationReport report = Decimate(&parallel, options);
    EXPECT_EQ(report.triangles_before, mesh.num_triangles());
    EXPECT_EQ(report.triangles_after, parallel.num_triangles());
    EXPECT_EQ(report.vertices_after, parallel.num_vertices());
    EXPECT_LE(report.max_collapse_error, options.max_error + 1e-12);
    EXPECT_LT(MaxDistanceToSphere(parallel, center, radius), options.max_error + original_error);
    // The locked seams cost some reduction, not much.
    EXPECT_LT(parallel.num_triangles(), serial_report.triangles_after * 13 / 10) << threads;
    const internal::MeshTopology topology = internal::AnalyseTopology(parallel);
    EXPECT_EQ(topology.boundary_edges, 0u) << threads;
    EXPECT_EQ(topology.non_manifold_edges, 0u) << threads;
    EXPECT_EQ(topology.inconsistent_edges, 0u) << threads;
    EXPECT_EQ(topology.euler_characteristic, 2) << threads;
    std::string why;
    EXPECT_TRUE(parallel.IsValid(&why)) << why;
    EXPECT_EQ(parallel.normals.size(), parallel.num_vertices());
  }
}

TEST(DecimationOptionsTest, Check) {
  DecimationOptions options;
  std::string why;
  EXPECT_TRUE(options.Check(&why));
  options.max_error = -1.0;
  EXPECT_FALSE(options.Check(&why));
}

}  // namespace
}  // namespace rgbd

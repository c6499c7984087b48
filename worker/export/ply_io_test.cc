#include "worker/export/ply_io.h"

#include <cstdio>
#include <cstring>
#include <filesystem>

#include <gtest/gtest.h>

#include "worker/meshing/internal/mesh_testing.h"
#include "worker/meshing/marching_cubes.h"

namespace rgbd {
namespace {

TriangleMesh ColouredSphere() {
  TriangleMesh mesh = ExtractMesh(internal::SphereVolume(Eigen::Vector3d(0.1, -0.2, 0.3), 0.15, 0.01, 0.04));
  for (size_t v = 0; v < mesh.num_vertices(); ++v) {
    const Eigen::Vector3f p = mesh.positions[v];
    mesh.colors[v] = {static_cast<uint8_t>(v % 256), static_cast<uint8_t>((p.y() + 1.0f) * 100.0f),
                      static_cast<uint8_t>(255 - v % 200)};
  }
  return mesh;
}

void ExpectSameMesh(const TriangleMesh& a, const TriangleMesh& b) {
  ASSERT_EQ(a.num_vertices(), b.num_vertices());
  ASSERT_EQ(a.num_triangles(), b.num_triangles());
  ASSERT_EQ(a.has_normals(), b.has_normals());
  ASSERT_EQ(a.has_colors(), b.has_colors());
  for (size_t v = 0; v < a.num_vertices(); ++v) {
    EXPECT_EQ(a.positions[v], b.positions[v]);
    if (a.has_normals()) {
      EXPECT_EQ(a.normals[v], b.normals[v]);
    }
    if (a.has_colors()) {
      EXPECT_EQ(a.colors[v], b.colors[v]);
    }
  }
  EXPECT_EQ(a.triangles, b.triangles);
}

TEST(PlyIoTest, RoundTripIsExact) {
  const TriangleMesh mesh = ColouredSphere();
  const std::string bytes = EncodePly(mesh);
  EXPECT_EQ(bytes.size(), PlySize(mesh));
  EXPECT_NE(bytes.find("format binary_little_endian 1.0"), std::string::npos);
  auto decoded = DecodePly(bytes);
  ASSERT_TRUE(decoded.ok()) << decoded.status();
  ExpectSameMesh(mesh, *decoded);
}

TEST(PlyIoTest, RoundTripWithoutAttributesAndThroughAFile) {
  TriangleMesh mesh = ColouredSphere();
  mesh.normals.clear();
  mesh.colors.clear();
  const std::string path =
      (std::filesystem::temp_directory_path() / ("ply_io_test_" + std::to_string(::getpid()) + ".ply")).string();
  ASSERT_TRUE(WritePly(path, mesh).ok());
  EXPECT_EQ(std::filesystem::file_size(path), PlySize(mesh));
  auto read = ReadPly(path);
  std::filesystem::remove(path);
  ASSERT_TRUE(read.ok()) << read.status();
  ExpectSameMesh(mesh, *read);
  EXPECT_FALSE(ReadPly(path).ok());  // gone
}

TEST(PlyIoTest, ReadsOtherLayouts) {
  // Double positions, colours before positions, an extra element, a quad with 32-bit counts.
  std::string bytes =
      "ply\nformat binary_little_endian 1.0\nelement vertex 4\nproperty uchar red\nproperty uchar green\n"
      "property uchar blue\nproperty double x\nproperty double y\nproperty double z\n"
      "element face 1\nproperty list uint uint vertex_indices\nelement extra 2\nproperty short s\nend_header\n";
  const double xyz[4][3] = {{0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0}};
  for (int v = 0; v < 4; ++v) {
    const uint8_t rgb[3] = {static_cast<uint8_t>(10 * v), 20, 30};
    bytes.append(reinterpret_cast<const char*>(rgb), 3);
    bytes.append(reinterpret_cast<const char*>(xyz[v]), sizeof(xyz[v]));
  }
  const uint32_t face[5] = {4, 0, 1, 2, 3};
  bytes.append(reinterpret_cast<const char*>(face), sizeof(face));
  bytes.append(4, '\0');
  auto mesh = DecodePly(bytes);
  ASSERT_TRUE(mesh.ok()) << mesh.status();
  ASSERT_EQ(mesh->num_vertices(), 4u);
  ASSERT_EQ(mesh->num_triangles(), 2u);  // the quad, fanned
  EXPECT_EQ(mesh->positions[2], Eigen::Vector3f(1, 1, 0));
  EXPECT_EQ(mesh->colors[3][0], 30);
  EXPECT_FALSE(mesh->has_normals());
}

TEST(PlyIoTest, RejectsBadInput) {
  EXPECT_FALSE(DecodePly("").ok());
  EXPECT_FALSE(DecodePly("not a ply").ok());
  EXPECT_EQ(DecodePly("ply\nformat ascii 1.0\nelement vertex 0\nend_header\n").status().code(),
            absl::StatusCode::kUnimplemented);
  const std::string bytes = EncodePly(ColouredSphere());
  EXPECT_EQ(DecodePly(bytes.substr(0, bytes.size() - 5)).status().code(), absl::StatusCode::kDataLoss);
  // An index out of range.
  TriangleMesh bad;
  bad.positions = {Eigen::Vector3f::Zero(), Eigen::Vector3f::UnitX(), Eigen::Vector3f::UnitY()};
  bad.triangles = {{0, 1, 7}};
  EXPECT_FALSE(WritePly("/tmp/never_written.ply", bad).ok());
  std::string encoded = EncodePly(bad);
  EXPECT_EQ(DecodePly(encoded).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace rgbd

#include "worker/export/draco_codec.h"

#include <cmath>
#include <unordered_map>

#include <gtest/gtest.h>

#include "worker/export/ply_io.h"
#include "worker/meshing/internal/mesh_testing.h"
#include "worker/meshing/marching_cubes.h"

namespace rgbd {
namespace {

// A sphere with a smooth colour gradient (like a textured surface).
TriangleMesh ColouredSphere() {
  TriangleMesh mesh = ExtractMesh(internal::SphereVolume(Eigen::Vector3d(0.05, 0.0, -0.1), 0.3, 0.01, 0.04));
  for (size_t v = 0; v < mesh.num_vertices(); ++v) {
    const Eigen::Vector3f p = mesh.positions[v];
    mesh.colors[v] = {static_cast<uint8_t>(128 + 400 * p.x()), static_cast<uint8_t>(128 + 400 * p.y()),
                      static_cast<uint8_t>(128 + 400 * p.z())};
  }
  return mesh;
}

// Finds, for every decoded vertex, the original vertex it came from (the nearest one; positions
// move by at most the quantisation step) and compares the attributes.
struct RoundTripErrors {
  double max_position = 0.0;
  double max_normal_deg = 0.0;
  int max_color = 0;
  size_t unmatched = 0;
};

RoundTripErrors Compare(const TriangleMesh& original, const TriangleMesh& decoded, double cell) {
  auto key = [cell](const Eigen::Vector3f& p) {
    const Eigen::Vector3i c = (p.cast<double>() / cell).array().floor().cast<int>();
    return (static_cast<int64_t>(c.x() & 0xfffff) << 40) | (static_cast<int64_t>(c.y() & 0xfffff) << 20) |
           static_cast<int64_t>(c.z() & 0xfffff);
  };
  std::unordered_multimap<int64_t, uint32_t> grid;
  for (uint32_t v = 0; v < original.num_vertices(); ++v) grid.emplace(key(original.positions[v]), v);
  RoundTripErrors errors;
  for (size_t v = 0; v < decoded.num_vertices(); ++v) {
    const Eigen::Vector3f p = decoded.positions[v];
    double best = 1e9;
    uint32_t best_index = 0;
    for (int dz = -1; dz <= 1; ++dz) {
      for (int dy = -1; dy <= 1; ++dy) {
        for (int dx = -1; dx <= 1; ++dx) {
          const auto range = grid.equal_range(key(p + Eigen::Vector3f(dx, dy, dz) * static_cast<float>(cell)));
          for (auto it = range.first; it != range.second; ++it) {
            const double d = (original.positions[it->second] - p).norm();
            if (d < best) {
              best = d;
              best_index = it->second;
            }
          }
        }
      }
    }
    if (best > cell) {
      ++errors.unmatched;
      continue;
    }
    errors.max_position = std::max(errors.max_position, best);
    if (decoded.has_normals()) {
      const double cosine = std::clamp(static_cast<double>(decoded.normals[v].dot(original.normals[best_index])), -1.0, 1.0);
      errors.max_normal_deg = std::max(errors.max_normal_deg, std::acos(cosine) * 180.0 / M_PI);
    }
    if (decoded.has_colors()) {
      for (int k = 0; k < 3; ++k) {
        errors.max_color = std::max(errors.max_color, std::abs(decoded.colors[v][k] - original.colors[best_index][k]));
      }
    }
  }
  return errors;
}

TEST(DracoCodecTest, RoundTripKeepsGeometryNormalsAndColours) {
  const TriangleMesh mesh = ColouredSphere();
  DracoOptions options;
  auto bytes = EncodeDraco(mesh, options);
  ASSERT_TRUE(bytes.ok()) << bytes.status();
  auto decoded = DecodeDraco(*bytes);
  ASSERT_TRUE(decoded.ok()) << decoded.status();
  std::string why;
  ASSERT_TRUE(decoded->IsValid(&why)) << why;
  ASSERT_TRUE(decoded->has_normals());
  ASSERT_TRUE(decoded->has_colors());
  EXPECT_EQ(decoded->num_triangles(), mesh.num_triangles());
  EXPECT_EQ(decoded->num_vertices(), mesh.num_vertices());
  // Quantisation step: the bounding box's largest side over 2^bits.
  const double extent = (mesh.BoundsMax() - mesh.BoundsMin()).maxCoeff();
  const double step = extent / std::ldexp(1.0, options.position_bits);
  const RoundTripErrors errors = Compare(mesh, *decoded, 0.002);
  EXPECT_EQ(errors.unmatched, 0u);
  EXPECT_LE(errors.max_position, std::sqrt(3.0) * step);
  EXPECT_LT(errors.max_normal_deg, 2.0);
  // Colours rounded to the centre of their 2^(8 - color_bits) bin.
  ASSERT_LT(options.color_bits, 8);
  EXPECT_LE(errors.max_color, 1 << (7 - options.color_bits));
  EXPECT_GT(errors.max_color, 0);
  // Same orientation: the decoded sphere's triangles still face outwards.
  const Eigen::Vector3d center(0.05, 0.0, -0.1);
  size_t inward = 0;
  for (const auto& t : decoded->triangles) {
    const Eigen::Vector3d a = decoded->positions[t[0]].cast<double>(), b = decoded->positions[t[1]].cast<double>(),
                          c = decoded->positions[t[2]].cast<double>();
    if ((b - a).cross(c - a).dot(a - center) < 0) ++inward;
  }
  EXPECT_EQ(inward, 0u);
  // Far smaller than the float32 PLY of the same mesh.
  EXPECT_LT(bytes->size() * 8, PlySize(mesh));
}

TEST(DracoCodecTest, EightColourBitsAreLossless) {
  const TriangleMesh mesh = ColouredSphere();
  DracoOptions lossless;
  lossless.color_bits = 8;
  lossless.normal_bits = 10;
  auto exact = EncodeDraco(mesh, lossless), reduced = EncodeDraco(mesh, DracoOptions{});
  ASSERT_TRUE(exact.ok() && reduced.ok());
  EXPECT_LT(reduced->size(), exact->size());
  auto decoded = DecodeDraco(*exact);
  ASSERT_TRUE(decoded.ok());
  const RoundTripErrors errors = Compare(mesh, *decoded, 0.002);
  EXPECT_EQ(errors.unmatched, 0u);
  EXPECT_EQ(errors.max_color, 0);
  EXPECT_LT(errors.max_normal_deg, 0.5);
  DracoOptions bad;
  bad.color_bits = 0;
  std::string why;
  EXPECT_FALSE(bad.Check(&why));
}

TEST(DracoCodecTest, FewerBitsAndHigherLevelsGiveSmallerFiles) {
  const TriangleMesh mesh = ColouredSphere();
  DracoOptions coarse;
  coarse.position_bits = 10;
  DracoOptions fine;
  fine.position_bits = 16;
  auto small = EncodeDraco(mesh, coarse), large = EncodeDraco(mesh, fine);
  ASSERT_TRUE(small.ok() && large.ok());
  EXPECT_LT(small->size(), large->size());
  DracoOptions fast;
  fast.compression_level = 0;
  DracoOptions smallest;
  smallest.compression_level = 10;
  auto quick = EncodeDraco(mesh, fast), best = EncodeDraco(mesh, smallest);
  ASSERT_TRUE(quick.ok() && best.ok());
  EXPECT_LE(best->size(), quick->size());
  auto decoded = DecodeDraco(*quick);
  ASSERT_TRUE(decoded.ok());
  EXPECT_EQ(decoded->num_triangles(), mesh.num_triangles());
}

TEST(DracoCodecTest, WithoutNormalsOrColours) {
  TriangleMesh mesh = ColouredSphere();
  mesh.colors.clear();
  DracoOptions options;
  options.normal_bits = 0;  // drop normals
  auto bytes = EncodeDraco(mesh, options);
  ASSERT_TRUE(bytes.ok());
  auto decoded = DecodeDraco(*bytes);
  ASSERT_TRUE(decoded.ok());
  EXPECT_FALSE(decoded->has_normals());
  EXPECT_FALSE(decoded->has_colors());
  EXPECT_EQ(decoded->num_triangles(), mesh.num_triangles());
}

TEST(DracoCodecTest, RejectsBadInput) {
  EXPECT_FALSE(DecodeDraco("").ok());
  EXPECT_FALSE(DecodeDraco("DRACO garbage").ok());
  EXPECT_FALSE(EncodeDraco(TriangleMesh{}).ok());
  DracoOptions bad;
  bad.position_bits = 0;
  EXPECT_FALSE(EncodeDraco(ColouredSphere(), bad).ok());
  std::string why;
  EXPECT_FALSE(bad.Check(&why));
}

}  // namespace
}  // namespace rgbd

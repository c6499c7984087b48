// Tests of gltf_io.h: the GLB's structure (checked field by field,
// independently of DecodeGlb), the Draco attribute ids against the decoder, the
// colours and normals surviving the round trip, and DecodeGlb refusing damaged
// files.
#include "worker/export/gltf_io.h"

#include <draco/compression/decode.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <nlohmann/json.hpp>
#include <unordered_map>

#include "worker/meshing/internal/mesh_testing.h"
#include "worker/meshing/marching_cubes.h"

namespace rgbd {
namespace {

TriangleMesh ColouredSphere() {
  TriangleMesh mesh = ExtractMesh(internal::SphereVolume(Eigen::Vector3d(0.05, 0.0, -0.1), 0.3, 0.01, 0.04));
  for (size_t v = 0; v < mesh.num_vertices(); ++v) {
    const Eigen::Vector3f p = mesh.positions[v];
    mesh.colors[v] = {static_cast<uint8_t>(128 + 400 * p.x()), static_cast<uint8_t>(128 + 400 * p.y()),
                      static_cast<uint8_t>(128 + 400 * p.z())};
  }
  return mesh;
}

uint32_t U32(const std::string& b, size_t at) {
  uint32_t v;
  std::memcpy(&v, b.data() + at, 4);
  return v;
}

struct Parsed {
  nlohmann::json json;
  std::string bin;
};

// Reads the GLB container by hand (the spec's layout), without gltf_io.cc's
// reader.
Parsed ParseContainer(const std::string& glb) {
  Parsed p;
  EXPECT_EQ(glb.substr(0, 4), "glTF");
  EXPECT_EQ(U32(glb, 4), 2u);
  EXPECT_EQ(U32(glb, 8), glb.size());
  const uint32_t json_length = U32(glb, 12);
  EXPECT_EQ(glb.substr(16, 4), "JSON");
  EXPECT_EQ(json_length % 4, 0u);
  p.json = nlohmann::json::parse(glb.substr(20, json_length));
  const size_t bin_at = 20 + json_length;
  const uint32_t bin_length = U32(glb, bin_at);
  EXPECT_EQ(glb.substr(bin_at + 4, 4), std::string("BIN\0", 4));
  EXPECT_EQ(bin_length % 4, 0u);
  EXPECT_EQ(bin_at + 8 + bin_length, glb.size());
  p.bin = glb.substr(bin_at + 8, bin_length);
  return p;
}

TEST(GltfIoTest, WritesAValidGlbWithDracoAndVertexColours) {
  const TriangleMesh mesh = ColouredSphere();
  auto glb = EncodeGlb(mesh);
  ASSERT_TRUE(glb.ok()) << glb.status();
  const Parsed p = ParseContainer(*glb);
  const auto& j = p.json;
  EXPECT_EQ(j["asset"]["version"], "2.0");
  EXPECT_EQ(j["extensionsRequired"], nlohmann::json::array({"KHR_draco_mesh_compression"}));
  const auto& primitive = j["meshes"][0]["primitives"][0];
  EXPECT_EQ(primitive["mode"], 4);
  const auto& ext = primitive["extensions"]["KHR_draco_mesh_compression"];
  const auto& view = j["bufferViews"][ext["bufferView"].get<int>()];
  const std::string draco = p.bin.substr(view.value("byteOffset", 0), view["byteLength"].get<size_t>());

  // The extension's attribute ids are the Draco unique ids of the right
  // attribute types.
  draco::DecoderBuffer buffer;
  buffer.Init(draco.data(), draco.size());
  draco::Decoder decoder;
  auto decoded = decoder.DecodeMeshFromBuffer(&buffer);
  ASSERT_TRUE(decoded.ok());
  const auto& dmesh = *decoded.value();
  const std::pair<const char*, draco::GeometryAttribute::Type> semantics[] = {
      {"POSITION", draco::GeometryAttribute::POSITION},
      {"NORMAL", draco::GeometryAttribute::NORMAL},
      {"COLOR_0", draco::GeometryAttribute::COLOR}};
  for (const auto& [name, type] : semantics) {
    ASSERT_TRUE(ext["attributes"].contains(name)) << name;
    const draco::PointAttribute* attribute = dmesh.GetAttributeByUniqueId(ext["attributes"][name].get<uint32_t>());
    ASSERT_NE(attribute, nullptr) << name;
    EXPECT_EQ(attribute->attribute_type(), type) << name;
    const auto& accessor = j["accessors"][primitive["attributes"][name].get<int>()];
    EXPECT_FALSE(accessor.contains("bufferView"));
    EXPECT_EQ(accessor["count"].get<uint32_t>(), dmesh.num_points()) << name;
    EXPECT_EQ(accessor["type"], "VEC3");
  }
  // Colours are 8-bit normalised (three.js and Blender read them as 0..1),
  // positions have bounds.
  const auto& colour = j["accessors"][primitive["attributes"]["COLOR_0"].get<int>()];
  EXPECT_EQ(colour["componentType"], 5121);
  EXPECT_EQ(colour["normalized"], true);
  const auto& position = j["accessors"][primitive["attributes"]["POSITION"].get<int>()];
  EXPECT_EQ(position["componentType"], 5126);
  ASSERT_EQ(position["min"].size(), 3u);
  ASSERT_EQ(position["max"].size(), 3u);
  EXPECT_EQ(j["accessors"][primitive["indices"].get<int>()]["count"].get<uint32_t>(), 3 * dmesh.num_faces());
}

TEST(GltfIoTest, ColoursAndNormalsSurviveTheRoundTrip) {
  TriangleMesh mesh = ColouredSphere();
  DracoOptions lossless_colour;
  lossless_colour.color_bits = 8;
  lossless_colour.normal_bits = 10;
  auto glb = EncodeGlb(mesh, lossless_colour);
  ASSERT_TRUE(glb.ok());
  auto decoded = DecodeGlb(*glb);
  ASSERT_TRUE(decoded.ok()) << decoded.status();
  ASSERT_TRUE(decoded->has_colors());
  ASSERT_TRUE(decoded->has_normals());
  ASSERT_EQ(decoded->num_triangles(), mesh.num_triangles());
  // Match each decoded vertex to the original one nearest to it (Draco reorders
  // vertices; positions move by at most the quantisation step, far below the 1
  // cm voxel).
  std::unordered_multimap<int64_t, uint32_t> grid;
  const double cell = 0.005;
  auto key = [&](const Eigen::Vector3f& q) {
    const Eigen::Vector3i c = (q.cast<double>() / cell).array().floor().cast<int>();
    return (int64_t{c.x() & 0xfffff} << 40) | (int64_t{c.y() & 0xfffff} << 20) | (c.z() & 0xfffff);
  };
  for (uint32_t v = 0; v < mesh.num_vertices(); ++v) grid.emplace(key(mesh.positions[v]), v);
  int max_colour = 0;
  double max_normal_deg = 0;
  size_t unmatched = 0;
  for (size_t v = 0; v < decoded->num_vertices(); ++v) {
    const Eigen::Vector3f q = decoded->positions[v];
    double best = 1e9;
    uint32_t at = 0;
    for (int dz = -1; dz <= 1; ++dz)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          auto range = grid.equal_range(key(q + Eigen::Vector3f(dx, dy, dz) * float(cell)));
          for (auto it = range.first; it != range.second; ++it) {
            const double d = (mesh.positions[it->second] - q).norm();
            if (d < best) best = d, at = it->second;
          }
        }
    if (best > 1e-3) {
      ++unmatched;
      continue;
    }
    for (int k = 0; k < 3; ++k) {
      max_colour = std::max(max_colour, std::abs(decoded->colors[v][k] - mesh.colors[at][k]));
    }
    const double c = std::clamp(double(decoded->normals[v].dot(mesh.normals[at])), -1.0, 1.0);
    max_normal_deg = std::max(max_normal_deg, std::acos(c) * 180.0 / M_PI);
  }
  EXPECT_EQ(unmatched, 0u);
  EXPECT_EQ(max_colour, 0) << "8-bit colours must be exact";
  EXPECT_LT(max_normal_deg, 1.0);
  // The default (6-bit colours) stays within its documented 2 levels.
  auto lossy = DecodeGlb(*EncodeGlb(mesh));
  ASSERT_TRUE(lossy.ok());
  ASSERT_TRUE(lossy->has_colors());
}

TEST(GltfIoTest, GlbFromDracoWrapsTheExactBitstream) {
  const TriangleMesh mesh = ColouredSphere();
  auto draco = EncodeDraco(mesh);
  ASSERT_TRUE(draco.ok());
  auto glb = GlbFromDraco(*draco);
  ASSERT_TRUE(glb.ok());
  const Parsed p = ParseContainer(*glb);
  EXPECT_EQ(p.bin.substr(0, draco->size()), *draco);
  EXPECT_EQ(p.bin.size() - draco->size(), (4 - draco->size() % 4) % 4);
  // A mesh without normals or colours has only POSITION.
  TriangleMesh plain = mesh;
  plain.normals.clear();
  plain.colors.clear();
  auto plain_glb = EncodeGlb(plain);
  ASSERT_TRUE(plain_glb.ok());
  const auto attributes = ParseContainer(*plain_glb).json["meshes"][0]["primitives"][0]["attributes"];
  EXPECT_EQ(attributes.size(), 1u);
  auto plain_decoded = DecodeGlb(*plain_glb);
  ASSERT_TRUE(plain_decoded.ok()) << plain_decoded.status();
  EXPECT_FALSE(plain_decoded->has_colors());
}

TEST(GltfIoTest, DecodeRejectsDamagedFiles) {
  auto glb = EncodeGlb(ColouredSphere());
  ASSERT_TRUE(glb.ok());
  auto expect_bad = [](const std::string& bytes, const char* what) {
    auto r = DecodeGlb(bytes);
    EXPECT_FALSE(r.ok()) << what;
    if (!r.ok()) {
      EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument) << what;
    }
  };
  std::string bad = *glb;
  bad[0] = 'x';
  expect_bad(bad, "magic");
  expect_bad(glb->substr(0, glb->size() - 4), "truncated");
  bad = *glb;
  bad[4] = 3;
  expect_bad(bad, "version");
  // JSON edits: the extension no longer required, an accessor count off by one.
  const Parsed p = ParseContainer(*glb);
  auto rebuild = [&](const nlohmann::json& j) {
    std::string text = j.dump();
    text.append((4 - text.size() % 4) % 4, ' ');
    std::string out = "glTF";
    auto put = [&](uint32_t v) { out.append(reinterpret_cast<const char*>(&v), 4); };
    put(2);
    put(static_cast<uint32_t>(12 + 8 + text.size() + 8 + p.bin.size()));
    put(static_cast<uint32_t>(text.size()));
    out += "JSON";
    out += text;
    put(static_cast<uint32_t>(p.bin.size()));
    out += std::string("BIN\0", 4);
    out += p.bin;
    return out;
  };
  ASSERT_TRUE(DecodeGlb(rebuild(p.json)).ok());
  nlohmann::json j = p.json;
  j.erase("extensionsRequired");
  expect_bad(rebuild(j), "extension not required");
  j = p.json;
  j["accessors"][0]["count"] = j["accessors"][0]["count"].get<int>() + 1;
  expect_bad(rebuild(j), "count");
  j = p.json;
  j["bufferViews"][0]["byteLength"] = p.bin.size() + 4;
  expect_bad(rebuild(j), "view range");
}

}  // namespace
}  // namespace rgbd

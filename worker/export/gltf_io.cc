#include "worker/export/gltf_io.h"

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <limits>
#include <nlohmann/json.hpp>

#include "absl/strings/str_cat.h"
#include "worker/export/file_util.h"

namespace rgbd {
namespace {

constexpr uint32_t kGlbMagic = 0x46546C67;  // "glTF"
constexpr uint32_t kGlbVersion = 2;
constexpr uint32_t kChunkJson = 0x4E4F534A;  // "JSON"
constexpr uint32_t kChunkBin = 0x004E4942;   // "BIN\0"
constexpr const char* kDraco = "KHR_draco_mesh_compression";
constexpr const char* kUnlit = "KHR_materials_unlit";
// glTF accessor component types.
constexpr int kUnsignedByte = 5121;
constexpr int kUnsignedInt = 5125;
constexpr int kFloat = 5126;
constexpr int kTriangles = 4;

void PutU32(uint32_t v, std::string* out) {
  for (int i = 0; i < 4; ++i) out->push_back(static_cast<char>(v >> (8 * i)));
}
uint32_t GetU32(const std::string& bytes, size_t at) {
  uint32_t v = 0;
  for (int i = 0; i < 4; ++i) v |= uint32_t{static_cast<unsigned char>(bytes[at + i])} << (8 * i);
  return v;
}

size_t Padded(size_t n) { return (n + 3) / 4 * 4; }

absl::Status Invalid(const std::string& why) { return absl::InvalidArgumentError("GLB: " + why); }

}  // namespace

absl::StatusOr<std::string> GlbFromDraco(const std::string& draco_bytes) {
  // Decoded once: the accessors must describe what a reader gets out of the
  // Draco data.
  auto decoded = DecodeDraco(draco_bytes);
  if (!decoded.ok()) return decoded.status();
  const TriangleMesh& mesh = *decoded;
  if (mesh.empty() || mesh.num_triangles() == 0) return Invalid("empty Draco mesh");
  Eigen::Vector3f lo = mesh.BoundsMin(), hi = mesh.BoundsMax();

  using nlohmann::json;
  json accessors = json::array();
  json draco_attributes = json::object();
  json attributes = json::object();
  // Draco attribute ids: EncodeDraco adds POSITION, then NORMAL, then COLOR, in
  // that order.
  int draco_id = 0;
  auto add_accessor = [&](const char* semantic, int component_type, bool normalized) {
    json a = {{"componentType", component_type}, {"count", mesh.num_vertices()}, {"type", "VEC3"}};
    if (normalized) a["normalized"] = true;
    if (std::string(semantic) == "POSITION") {
      a["min"] = {lo.x(), lo.y(), lo.z()};
      a["max"] = {hi.x(), hi.y(), hi.z()};
    }
    attributes[semantic] = accessors.size();
    draco_attributes[semantic] = draco_id++;
    accessors.push_back(a);
  };
  add_accessor("POSITION", kFloat, false);
  if (mesh.has_normals()) add_accessor("NORMAL", kFloat, false);
  if (mesh.has_colors()) add_accessor("COLOR_0", kUnsignedByte, true);
  const size_t indices = accessors.size();
  accessors.push_back({{"componentType", kUnsignedInt}, {"count", 3 * mesh.num_triangles()}, {"type", "SCALAR"}});

  const json gltf = {
      {"asset", {{"version", "2.0"}, {"generator", "rgbd worker/export (gltf_io.cc)"}}},
      {"extensionsUsed", {kDraco, kUnlit}},
      {"extensionsRequired", {kDraco}},
      {"scene", 0},
      {"scenes", {{{"nodes", {0}}}}},
      // 180 degrees about x: camera y-down, z-forward to glTF's y-up.
      {"nodes", {{{"mesh", 0}, {"name", "scan"}, {"rotation", {1.0, 0.0, 0.0, 0.0}}}}},
      {"materials",
       {{{"name", "vertex_colours"},
         {"pbrMetallicRoughness",
          {{"baseColorFactor", {1.0, 1.0, 1.0, 1.0}}, {"metallicFactor", 0.0}, {"roughnessFactor", 1.0}}},
         {"doubleSided", true},
         {"extensions", {{kUnlit, json::object()}}}}}},
      {"meshes",
       {{{"name", "scan"},
         {"primitives",
          {{{"attributes", attributes},
            {"indices", indices},
            {"material", 0},
            {"mode", kTriangles},
            {"extensions", {{kDraco, {{"bufferView", 0}, {"attributes", draco_attributes}}}}}}}}}}},
      {"accessors", accessors},
      {"bufferViews", {{{"buffer", 0}, {"byteOffset", 0}, {"byteLength", draco_bytes.size()}}}},
      {"buffers", {{{"byteLength", draco_bytes.size()}}}},
  };
  std::string json_text = gltf.dump();
  json_text.append(Padded(json_text.size()) - json_text.size(), ' ');
  const size_t bin_size = Padded(draco_bytes.size());
  const size_t total = 12 + 8 + json_text.size() + 8 + bin_size;
  if (total > std::numeric_limits<uint32_t>::max()) return Invalid("mesh too large for GLB");
  std::string out;
  out.reserve(total);
  PutU32(kGlbMagic, &out);
  PutU32(kGlbVersion, &out);
  PutU32(static_cast<uint32_t>(total), &out);
  PutU32(static_cast<uint32_t>(json_text.size()), &out);
  PutU32(kChunkJson, &out);
  out += json_text;
  PutU32(static_cast<uint32_t>(bin_size), &out);
  PutU32(kChunkBin, &out);
  out += draco_bytes;
  out.append(bin_size - draco_bytes.size(), '\0');
  return out;
}

absl::StatusOr<std::string> EncodeGlb(const TriangleMesh& mesh, const DracoOptions& options) {
  auto draco = EncodeDraco(mesh, options);
  if (!draco.ok()) return draco.status();
  return GlbFromDraco(*draco);
}

absl::StatusOr<TriangleMesh> DecodeGlb(const std::string& bytes) {
  if (bytes.size() < 12 + 8) return Invalid("shorter than a header and one chunk");
  if (GetU32(bytes, 0) != kGlbMagic) return Invalid("no glTF magic");
  if (GetU32(bytes, 4) != kGlbVersion) return Invalid("not version 2");
  if (GetU32(bytes, 8) != bytes.size()) return Invalid("header length differs from the file size");
  const uint32_t json_length = GetU32(bytes, 12);
  if (GetU32(bytes, 16) != kChunkJson) return Invalid("first chunk is not JSON");
  if (json_length % 4 != 0) return Invalid("JSON chunk not 4-byte aligned");
  if (size_t{20} + json_length > bytes.size()) return Invalid("JSON chunk overruns the file");
  nlohmann::json gltf = nlohmann::json::parse(bytes.begin() + 20, bytes.begin() + 20 + json_length, nullptr,
                                              /*allow_exceptions=*/false);
  if (gltf.is_discarded() || !gltf.is_object()) return Invalid("JSON chunk does not parse");
  std::string bin;
  const size_t bin_at = 20 + json_length;
  if (bin_at < bytes.size()) {
    if (bin_at + 8 > bytes.size()) return Invalid("truncated BIN chunk header");
    const uint32_t bin_length = GetU32(bytes, bin_at);
    if (GetU32(bytes, bin_at + 4) != kChunkBin) return Invalid("second chunk is not BIN");
    if (bin_length % 4 != 0) return Invalid("BIN chunk not 4-byte aligned");
    if (bin_at + 8 + bin_length != bytes.size()) return Invalid("BIN chunk length differs from the file");
    bin = bytes.substr(bin_at + 8, bin_length);
  }
  try {
    if (gltf.at("asset").at("version") != "2.0") return Invalid("asset.version is not 2.0");
    auto listed = [&](const char* list, const char* name) {
      if (!gltf.contains(list)) return false;
      const auto& l = gltf.at(list);
      return std::find(l.begin(), l.end(), name) != l.end();
    };
    if (!listed("extensionsUsed", kDraco) || !listed("extensionsRequired", kDraco)) {
      return Invalid(
          "KHR_draco_mesh_compression not in extensionsUsed and "
          "extensionsRequired");
    }
    const auto& buffers = gltf.at("buffers");
    if (buffers.size() != 1 || buffers[0].contains("uri")) return Invalid("expected one GLB buffer");
    const size_t buffer_length = buffers[0].at("byteLength").get<size_t>();
    if (buffer_length > bin.size()) return Invalid("buffer longer than the BIN chunk");
    const auto& views = gltf.at("bufferViews");
    for (const auto& view : views) {
      const size_t offset = view.value("byteOffset", size_t{0});
      if (view.at("buffer").get<size_t>() != 0 || offset + view.at("byteLength").get<size_t>() > buffer_length) {
        return Invalid("buffer view out of range");
      }
    }
    const auto& scene_nodes = gltf.at("scenes").at(gltf.value("scene", 0)).at("nodes");
    const auto& node = gltf.at("nodes").at(scene_nodes.at(0).get<size_t>());
    const auto& primitive = gltf.at("meshes").at(node.at("mesh").get<size_t>()).at("primitives").at(0);
    if (primitive.value("mode", kTriangles) != kTriangles) return Invalid("primitive is not triangles");
    const auto& ext = primitive.at("extensions").at(kDraco);
    const auto& view = views.at(ext.at("bufferView").get<size_t>());
    const std::string draco = bin.substr(view.value("byteOffset", size_t{0}), view.at("byteLength").get<size_t>());
    auto mesh = DecodeDraco(draco);
    if (!mesh.ok()) return mesh.status();
    const auto& accessors = gltf.at("accessors");
    for (const auto& [semantic, index] : primitive.at("attributes").items()) {
      const auto& accessor = accessors.at(index.get<size_t>());
      if (accessor.contains("bufferView")) return Invalid("Draco accessor with a buffer view");
      if (!ext.at("attributes").contains(semantic))
        return Invalid("attribute " + semantic + " not in the Draco extension");
      if (accessor.at("count").get<size_t>() != mesh->num_vertices()) {
        return Invalid(absl::StrCat(semantic, " accessor count ", accessor.at("count").get<size_t>(), ", Draco has ",
                                    mesh->num_vertices(), " vertices"));
      }
      if (accessor.at("type") != "VEC3") return Invalid(semantic + " is not VEC3");
      const int type = accessor.at("componentType").get<int>();
      if (semantic == "POSITION") {
        if (type != kFloat || !accessor.contains("min") || !accessor.contains("max")) {
          return Invalid("POSITION must be float with min and max");
        }
        const Eigen::Vector3f lo = mesh->BoundsMin(), hi = mesh->BoundsMax();
        for (int k = 0; k < 3; ++k) {
          if (std::abs(accessor.at("min")[k].get<double>() - lo[k]) > 1e-4 ||
              std::abs(accessor.at("max")[k].get<double>() - hi[k]) > 1e-4) {
            return Invalid("POSITION min/max differ from the decoded bounds");
          }
        }
      } else if (semantic == "NORMAL") {
        if (type != kFloat || !mesh->has_normals()) return Invalid("NORMAL must be float and decoded");
      } else if (semantic == "COLOR_0") {
        if (!(type == kFloat || (type == kUnsignedByte && accessor.value("normalized", false))) ||
            !mesh->has_colors()) {
          return Invalid("COLOR_0 must be float or normalised unsigned byte, and decoded");
        }
      }
    }
    if (!primitive.at("attributes").contains("POSITION")) return Invalid("no POSITION");
    if (primitive.contains("indices")) {
      const auto& accessor = accessors.at(primitive.at("indices").get<size_t>());
      if (accessor.at("count").get<size_t>() != 3 * mesh->num_triangles()) {
        return Invalid("indices accessor count differs from the Draco triangles");
      }
    }
    return mesh;
  } catch (const nlohmann::json::exception& e) {
    return Invalid(absl::StrCat("missing or malformed field: ", e.what()));
  }
}

absl::Status WriteGlb(const std::string& path, const TriangleMesh& mesh, const DracoOptions& options) {
  auto bytes = EncodeGlb(mesh, options);
  if (!bytes.ok()) return bytes.status();
  return internal::WriteFileAtomically(path, *bytes);
}

}  // namespace rgbd

#include "worker/export/draco_codec.h"

#include <array>

#include <memory>
#include <sstream>

#include "draco/compression/decode.h"
#include "draco/compression/encode.h"
#include "draco/mesh/mesh.h"
#include "worker/export/file_util.h"

namespace rgbd {

bool DracoOptions::Check(std::string* why) const {
  std::ostringstream error;
  if (position_bits < 1 || position_bits > 30) error << "position_bits must be in [1, 30]; ";
  if (normal_bits < 0 || normal_bits > 30) error << "normal_bits must be in [0, 30]; ";
  if (compression_level < 0 || compression_level > 10) error << "compression_level must be in [0, 10]; ";
  if (color_bits < 1 || color_bits > 8) error << "color_bits must be in [1, 8]; ";
  if (why != nullptr) *why = error.str();
  return error.str().empty();
}

namespace {

int AddAttribute(draco::Mesh* mesh, draco::GeometryAttribute::Type type, draco::DataType data_type,
                 bool normalized, int byte_size) {
  draco::GeometryAttribute attribute;
  attribute.Init(type, nullptr, 3, data_type, normalized, byte_size * 3, 0);
  return mesh->AddAttribute(attribute, /*identity_mapping=*/true, mesh->num_points());
}

}  // namespace

absl::StatusOr<std::string> EncodeDraco(const TriangleMesh& mesh, const DracoOptions& options) {
  std::string why;
  if (!options.Check(&why)) return absl::InvalidArgumentError("DracoOptions: " + why);
  if (!mesh.IsValid(&why)) return absl::InvalidArgumentError("invalid mesh: " + why);
  if (mesh.num_triangles() == 0) return absl::InvalidArgumentError("Draco needs at least one triangle");
  draco::Mesh out;
  out.set_num_points(static_cast<uint32_t>(mesh.num_vertices()));
  const int position_id = AddAttribute(&out, draco::GeometryAttribute::POSITION, draco::DT_FLOAT32, false, 4);
  draco::PointAttribute* positions = out.attribute(position_id);
  for (uint32_t v = 0; v < mesh.num_vertices(); ++v) {
    positions->SetAttributeValue(draco::AttributeValueIndex(v), mesh.positions[v].data());
  }
  const bool with_normals = mesh.has_normals() && options.normal_bits > 0;
  if (with_normals) {
    const int id = AddAttribute(&out, draco::GeometryAttribute::NORMAL, draco::DT_FLOAT32, false, 4);
    draco::PointAttribute* normals = out.attribute(id);
    for (uint32_t v = 0; v < mesh.num_vertices(); ++v) {
      normals->SetAttributeValue(draco::AttributeValueIndex(v), mesh.normals[v].data());
    }
  }
  if (mesh.has_colors()) {
    const int id = AddAttribute(&out, draco::GeometryAttribute::COLOR, draco::DT_UINT8, true, 1);
    draco::PointAttribute* colors = out.attribute(id);
    const int shift = 8 - options.color_bits;
    const int half = shift > 0 ? 1 << (shift - 1) : 0;
    for (uint32_t v = 0; v < mesh.num_vertices(); ++v) {
      std::array<uint8_t, 3> c = mesh.colors[v];
      for (uint8_t& channel : c) channel = static_cast<uint8_t>(((channel >> shift) << shift) | half);
      colors->SetAttributeValue(draco::AttributeValueIndex(v), c.data());
    }
  }
  out.SetNumFaces(mesh.num_triangles());
  for (uint32_t f = 0; f < mesh.num_triangles(); ++f) {
    const auto& t = mesh.triangles[f];
    out.SetFace(draco::FaceIndex(f), {draco::PointIndex(t[0]), draco::PointIndex(t[1]), draco::PointIndex(t[2])});
  }
  draco::Encoder encoder;
  encoder.SetAttributeQuantization(draco::GeometryAttribute::POSITION, options.position_bits);
  if (with_normals) encoder.SetAttributeQuantization(draco::GeometryAttribute::NORMAL, options.normal_bits);
  const int speed = 10 - options.compression_level;
  encoder.SetSpeedOptions(speed, speed);
  encoder.SetEncodingMethod(draco::MESH_EDGEBREAKER_ENCODING);
  draco::EncoderBuffer buffer;
  const draco::Status status = encoder.EncodeMeshToBuffer(out, &buffer);
  if (!status.ok()) return absl::InternalError("Draco encoding failed: " + status.error_msg_string());
  return std::string(buffer.data(), buffer.size());
}

absl::StatusOr<TriangleMesh> DecodeDraco(const std::string& bytes) {
  draco::DecoderBuffer buffer;
  buffer.Init(bytes.data(), bytes.size());
  draco::Decoder decoder;
  auto decoded = decoder.DecodeMeshFromBuffer(&buffer);
  if (!decoded.ok()) {
    return absl::InvalidArgumentError("Draco decoding failed: " + decoded.status().error_msg_string());
  }
  const std::unique_ptr<draco::Mesh> in = std::move(decoded).value();
  const draco::PointAttribute* positions = in->GetNamedAttribute(draco::GeometryAttribute::POSITION);
  if (positions == nullptr) return absl::InvalidArgumentError("Draco mesh without positions");
  const draco::PointAttribute* normals = in->GetNamedAttribute(draco::GeometryAttribute::NORMAL);
  const draco::PointAttribute* colors = in->GetNamedAttribute(draco::GeometryAttribute::COLOR);
  TriangleMesh mesh;
  const uint32_t n = in->num_points();
  mesh.positions.resize(n);
  if (normals != nullptr) mesh.normals.resize(n);
  if (colors != nullptr) mesh.colors.resize(n);
  for (uint32_t v = 0; v < n; ++v) {
    const draco::PointIndex point(v);
    float xyz[3];
    if (!positions->ConvertValue<float, 3>(positions->mapped_index(point), xyz)) {
      return absl::InvalidArgumentError("Draco positions not convertible to float");
    }
    mesh.positions[v] = Eigen::Vector3f(xyz[0], xyz[1], xyz[2]);
    if (normals != nullptr) {
      float normal[3];
      if (!normals->ConvertValue<float, 3>(normals->mapped_index(point), normal)) {
        return absl::InvalidArgumentError("Draco normals not convertible to float");
      }
      mesh.normals[v] = Eigen::Vector3f(normal[0], normal[1], normal[2]);
    }
    if (colors != nullptr) {
      uint8_t rgb[4] = {0, 0, 0, 0};
      if (colors->num_components() < 3 || !colors->ConvertValue<uint8_t>(colors->mapped_index(point), 3, rgb)) {
        return absl::InvalidArgumentError("Draco colours not convertible to 8-bit RGB");
      }
      mesh.colors[v] = {rgb[0], rgb[1], rgb[2]};
    }
  }
  mesh.triangles.resize(in->num_faces());
  for (uint32_t f = 0; f < in->num_faces(); ++f) {
    const draco::Mesh::Face& face = in->face(draco::FaceIndex(f));
    mesh.triangles[f] = {face[0].value(), face[1].value(), face[2].value()};
  }
  return mesh;
}

absl::Status WriteDraco(const std::string& path, const TriangleMesh& mesh, const DracoOptions& options) {
  auto bytes = EncodeDraco(mesh, options);
  if (!bytes.ok()) return bytes.status();
  return internal::WriteFileAtomically(path, *bytes);
}

absl::StatusOr<TriangleMesh> ReadDraco(const std::string& path) {
  auto bytes = internal::ReadWholeFile(path);
  if (!bytes.ok()) return bytes.status();
  return DecodeDraco(*bytes);
}

}  // namespace rgbd

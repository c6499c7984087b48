#include "worker/export/ply_io.h"

#include <bit>
#include <cstring>
#include <sstream>
#include <vector>

#include "absl/strings/str_cat.h"
#include "worker/export/file_util.h"

namespace rgbd {
namespace {

static_assert(std::endian::native == std::endian::little, "the PLY writer assumes a little-endian host");

std::string Header(const TriangleMesh& mesh) {
  std::ostringstream header;
  header << "ply\nformat binary_little_endian 1.0\ncomment rgbd_recon TSDF mesh\n";
  header << "element vertex " << mesh.num_vertices() << "\n";
  header << "property float x\nproperty float y\nproperty float z\n";
  if (mesh.has_normals()) header << "property float nx\nproperty float ny\nproperty float nz\n";
  if (mesh.has_colors()) header << "property uchar red\nproperty uchar green\nproperty uchar blue\n";
  header << "element face " << mesh.num_triangles() << "\n";
  header << "property list uchar int vertex_indices\nend_header\n";
  return header.str();
}

template <typename T>
void Append(std::string* out, const T& value) {
  const size_t at = out->size();
  out->resize(at + sizeof(T));
  std::memcpy(out->data() + at, &value, sizeof(T));
}

// Size in bytes of a PLY scalar type name, or 0 when unknown.
int TypeSize(const std::string& type) {
  if (type == "char" || type == "uchar" || type == "int8" || type == "uint8") return 1;
  if (type == "short" || type == "ushort" || type == "int16" || type == "uint16") return 2;
  if (type == "int" || type == "uint" || type == "int32" || type == "uint32" || type == "float" ||
      type == "float32") {
    return 4;
  }
  if (type == "double" || type == "float64") return 8;
  return 0;
}

// Reads one scalar of the named type as a double.
double ReadScalar(const char* data, const std::string& type) {
  auto get = [data](auto value) {
    std::memcpy(&value, data, sizeof(value));
    return static_cast<double>(value);
  };
  if (type == "char" || type == "int8") return get(int8_t{});
  if (type == "uchar" || type == "uint8") return get(uint8_t{});
  if (type == "short" || type == "int16") return get(int16_t{});
  if (type == "ushort" || type == "uint16") return get(uint16_t{});
  if (type == "int" || type == "int32") return get(int32_t{});
  if (type == "uint" || type == "uint32") return get(uint32_t{});
  if (type == "float" || type == "float32") return get(float{});
  return get(double{});
}

struct Property {
  std::string name, type;
  bool is_list = false;
  std::string count_type, index_type;
};

struct Element {
  std::string name;
  size_t count = 0;
  std::vector<Property> properties;
};

}  // namespace

size_t PlySize(const TriangleMesh& mesh) {
  const size_t per_vertex = 12 + (mesh.has_normals() ? 12 : 0) + (mesh.has_colors() ? 3 : 0);
  return Header(mesh).size() + mesh.num_vertices() * per_vertex + mesh.num_triangles() * 13;
}

std::string EncodePly(const TriangleMesh& mesh) {
  std::string out = Header(mesh);
  out.reserve(PlySize(mesh));
  for (size_t v = 0; v < mesh.num_vertices(); ++v) {
    for (int k = 0; k < 3; ++k) Append(&out, mesh.positions[v][k]);
    if (mesh.has_normals()) {
      for (int k = 0; k < 3; ++k) Append(&out, mesh.normals[v][k]);
    }
    if (mesh.has_colors()) {
      for (int k = 0; k < 3; ++k) Append(&out, mesh.colors[v][k]);
    }
  }
  for (const auto& triangle : mesh.triangles) {
    Append(&out, uint8_t{3});
    for (const uint32_t index : triangle) Append(&out, static_cast<int32_t>(index));
  }
  return out;
}

absl::StatusOr<TriangleMesh> DecodePly(const std::string& bytes) {
  const size_t header_end = bytes.find("end_header\n");
  if (bytes.rfind("ply\n", 0) != 0 || header_end == std::string::npos) {
    return absl::InvalidArgumentError("not a PLY file (missing 'ply' or 'end_header')");
  }
  std::istringstream header(bytes.substr(0, header_end));
  std::string line;
  std::vector<Element> elements;
  bool binary_little_endian = false;
  while (std::getline(header, line)) {
    std::istringstream words(line);
    std::string keyword;
    words >> keyword;
    if (keyword == "format") {
      std::string format;
      words >> format;
      binary_little_endian = format == "binary_little_endian";
    } else if (keyword == "element") {
      Element element;
      words >> element.name >> element.count;
      elements.push_back(element);
    } else if (keyword == "property") {
      if (elements.empty()) return absl::InvalidArgumentError("PLY property before any element");
      Property property;
      std::string type;
      words >> type;
      if (type == "list") {
        property.is_list = true;
        words >> property.count_type >> property.index_type >> property.name;
        if (TypeSize(property.count_type) == 0 || TypeSize(property.index_type) == 0) {
          return absl::InvalidArgumentError("PLY list of unknown type: " + line);
        }
      } else {
        property.type = type;
        words >> property.name;
        if (TypeSize(type) == 0) return absl::InvalidArgumentError("PLY property of unknown type: " + line);
      }
      elements.back().properties.push_back(property);
    }
  }
  if (!binary_little_endian) {
    return absl::UnimplementedError("only binary_little_endian PLY files are supported");
  }
  TriangleMesh mesh;
  const char* data = bytes.data() + header_end + std::strlen("end_header\n");
  const char* end = bytes.data() + bytes.size();
  auto need = [&](size_t n) { return static_cast<size_t>(end - data) >= n; };
  for (const Element& element : elements) {
    if (element.name == "vertex") {
      int px = -1, py = -1, pz = -1, nx = -1, ny = -1, nz = -1, red = -1, green = -1, blue = -1;
      std::vector<int> offsets;
      int stride = 0;
      for (size_t p = 0; p < element.properties.size(); ++p) {
        const Property& property = element.properties[p];
        if (property.is_list) return absl::InvalidArgumentError("PLY vertex lists are not supported");
        offsets.push_back(stride);
        stride += TypeSize(property.type);
        const std::string& name = property.name;
        const int index = static_cast<int>(p);
        if (name == "x") px = index;
        if (name == "y") py = index;
        if (name == "z") pz = index;
        if (name == "nx") nx = index;
        if (name == "ny") ny = index;
        if (name == "nz") nz = index;
        if (name == "red" || name == "r") red = index;
        if (name == "green" || name == "g") green = index;
        if (name == "blue" || name == "b") blue = index;
      }
      if (px < 0 || py < 0 || pz < 0) return absl::InvalidArgumentError("PLY vertices without x, y, z");
      const bool has_normals = nx >= 0 && ny >= 0 && nz >= 0;
      const bool has_colors = red >= 0 && green >= 0 && blue >= 0;
      if (!need(element.count * static_cast<size_t>(stride))) {
        return absl::DataLossError("PLY file truncated in the vertex data");
      }
      mesh.positions.resize(element.count);
      if (has_normals) mesh.normals.resize(element.count);
      if (has_colors) mesh.colors.resize(element.count);
      auto value = [&](int property) {
        return ReadScalar(data + offsets[property], element.properties[property].type);
      };
      auto color = [&](int property) {
        const std::string& type = element.properties[property].type;
        const double raw = value(property);
        const double scaled = (type == "float" || type == "float32" || type == "double" || type == "float64")
                                  ? raw * 255.0
                                  : raw;
        return static_cast<uint8_t>(std::clamp(scaled + 0.5, 0.0, 255.0));
      };
      for (size_t v = 0; v < element.count; ++v, data += stride) {
        mesh.positions[v] = Eigen::Vector3f(value(px), value(py), value(pz));
        if (has_normals) mesh.normals[v] = Eigen::Vector3f(value(nx), value(ny), value(nz));
        if (has_colors) mesh.colors[v] = {color(red), color(green), color(blue)};
      }
    } else if (element.name == "face") {
      if (element.properties.size() != 1 || !element.properties[0].is_list) {
        return absl::InvalidArgumentError("PLY faces must have exactly one list property");
      }
      const Property& list = element.properties[0];
      const int count_size = TypeSize(list.count_type), index_size = TypeSize(list.index_type);
      mesh.triangles.reserve(element.count);
      for (size_t f = 0; f < element.count; ++f) {
        if (!need(count_size)) return absl::DataLossError("PLY file truncated in the face data");
        const int corners = static_cast<int>(ReadScalar(data, list.count_type));
        data += count_size;
        if (corners < 3 || !need(static_cast<size_t>(corners) * index_size)) {
          return absl::DataLossError("PLY face with a bad corner count or truncated");
        }
        std::vector<uint32_t> polygon(corners);
        for (int k = 0; k < corners; ++k, data += index_size) {
          const double index = ReadScalar(data, list.index_type);
          if (index < 0 || index >= static_cast<double>(mesh.positions.size())) {
            return absl::InvalidArgumentError(absl::StrCat("PLY face index out of range: ", index));
          }
          polygon[k] = static_cast<uint32_t>(index);
        }
        for (int k = 1; k + 1 < corners; ++k) mesh.triangles.push_back({polygon[0], polygon[k], polygon[k + 1]});
      }
    } else {
      size_t stride = 0;
      for (const Property& property : element.properties) {
        if (property.is_list) return absl::UnimplementedError("PLY list in element " + element.name);
        stride += TypeSize(property.type);
      }
      if (!need(stride * element.count)) return absl::DataLossError("PLY file truncated in " + element.name);
      data += stride * element.count;
    }
  }
  return mesh;
}

absl::Status WritePly(const std::string& path, const TriangleMesh& mesh) {
  std::string why;
  if (!mesh.IsValid(&why)) return absl::InvalidArgumentError("invalid mesh: " + why);
  return internal::WriteFileAtomically(path, EncodePly(mesh));
}

absl::StatusOr<TriangleMesh> ReadPly(const std::string& path) {
  auto bytes = internal::ReadWholeFile(path);
  if (!bytes.ok()) return bytes.status();
  auto mesh = DecodePly(*bytes);
  if (!mesh.ok()) return absl::Status(mesh.status().code(), path + ": " + std::string(mesh.status().message()));
  return mesh;
}

}  // namespace rgbd

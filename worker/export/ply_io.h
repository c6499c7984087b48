// Binary little-endian PLY (Turk 1994) for TriangleMesh: the `mesh.ply` artifact.
//
// Written layout: `element vertex` with float x, y, z, then float nx, ny, nz when the mesh has
// normals, then uchar red, green, blue when it has colours; `element face` with
// `property list uchar int vertex_indices`. The reader accepts binary little-endian files with
// any scalar property types and order (x/y/z required; normals and colours optional; colours as
// uchar, or as float/double in [0, 1]), face lists with 8/16/32-bit counts and indices, and skips
// other fixed-size elements. ASCII and big-endian files are rejected with a message.
#pragma once

#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "worker/meshing/triangle_mesh.h"

namespace rgbd {

// The file's bytes.
std::string EncodePly(const TriangleMesh& mesh);
absl::StatusOr<TriangleMesh> DecodePly(const std::string& bytes);

absl::Status WritePly(const std::string& path, const TriangleMesh& mesh);
absl::StatusOr<TriangleMesh> ReadPly(const std::string& path);

// Size in bytes EncodePly() produces for a mesh, without encoding it.
size_t PlySize(const TriangleMesh& mesh);

}  // namespace rgbd

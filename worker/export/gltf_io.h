// glTF 2.0 binary (.glb, Khronos glTF 2.0 specification, section "GLB File
// Format Specification") with the KHR_draco_mesh_compression extension for
// TriangleMesh: the `mesh.glb` artifact, for three.js, Blender and Cesium.
//
// Layout written: a 12-byte header ("glTF", version 2, total length), a JSON
// chunk (padded with spaces to 4 bytes) and a BIN chunk (padded with zeros)
// holding exactly the Draco bitstream of EncodeDraco (positions, normals when
// present, 8-bit RGB colours when present). The JSON has one scene with one
// node and one mesh of one triangle primitive (mode 4) whose
// KHR_draco_mesh_compression extension points at that buffer view, with the
// Draco attribute ids of POSITION, NORMAL and COLOR_0. The primitive's
// accessors (no buffer view, as the extension requires) describe the decoded
// data: POSITION float VEC3 with its min/max, NORMAL float VEC3, COLOR_0
// normalised unsigned byte VEC3 (so colours stay 8-bit, not float), indices
// uint32. Counts and bounds are taken from decoding the Draco bytes once, since
// Draco's edgebreaker may change the vertex count and the quantisation changes
// the bounds slightly.
//
// Frames: our world frame is the first camera's (x right, y down, z forward,
// metres); glTF is y-up, so the node carries a rotation of 180 degrees about x
// (quaternion [1, 0, 0, 0]). The material is white, non-metallic, fully rough
// and marked KHR_materials_unlit (used, not required): a scan's colours are
// measured, not lit.
#pragma once

#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "worker/export/draco_codec.h"
#include "worker/meshing/triangle_mesh.h"

namespace rgbd {

// The GLB of a mesh (Draco-encoded with `options`).
absl::StatusOr<std::string> EncodeGlb(const TriangleMesh& mesh, const DracoOptions& options = {});
// The GLB around an existing Draco bitstream (e.g. the bytes of `mesh.drc`),
// decoded once here.
absl::StatusOr<std::string> GlbFromDraco(const std::string& draco_bytes);

// Checks a GLB's structure (header, chunk types, lengths and alignment, JSON
// fields that glTF 2.0 and KHR_draco_mesh_compression require, buffer view and
// accessor ranges) and decodes its first primitive's Draco data; the decoded
// counts must match the accessors. Returns the mesh. kInvalidArgument with the
// first problem found otherwise.
absl::StatusOr<TriangleMesh> DecodeGlb(const std::string& bytes);

absl::Status WriteGlb(const std::string& path, const TriangleMesh& mesh, const DracoOptions& options = {});

}  // namespace rgbd

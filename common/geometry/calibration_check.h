// The values a sensor calibration (RgbdCalibration, camera.h) must have before any pipeline stage
// may use it: the one check behind CreateSession (server/api/convert.cc, docs/api.md "Shared
// messages") and the dataset readers (common/dataset), so the server refuses exactly what the
// pipeline could not use, with the field's name in the message.
//
// Rules (units: pixels unless said otherwise):
//   width, height            1..kMaxImageSide each, width * height <= kMaxImagePixels
//   fx, fy                   finite, in (0, kMaxFocalLengthPixels]
//   cx, cy                   finite, inside the image: 0 <= cx <= width, 0 <= cy <= height
//   distortion               finite, |k| <= kMaxDistortionMagnitude
//   color_from_depth         finite; rotation orthonormal with determinant +1 (to 1e-3);
//                            |translation| <= kMaxBaselineMetres
//   depth_units_per_metre    finite, in (0, kMaxDepthUnitsPerMetre]
//   depth_to_color_affine    finite, its 2x2 part invertible (|det| >= 1e-6)
//   depth_registered_to_color  only with equal colour and depth image sizes (pixel (u, v) of one
//                            is pixel (u, v) of the other)
#pragma once

#include <cstdint>
#include <string>

#include "absl/status/status.h"
#include "common/geometry/camera.h"

namespace rgbd {

// Largest image side and area a session may declare. 16 MP covers the colour cameras of RGB-D
// sensors (Azure Kinect 4096x3072, 4K UHD 3840x2160, a 12 MP phone 4032x3024) while one decoded
// frame stays within 48 MiB of colour and 32 MiB of depth on the server (it decodes every frame
// to check it, bounded by the declared size). Before, 16384x16384 was accepted: 768 MiB of
// colour per frame to decode, which no payload within max_payload_bytes could reasonably match.
inline constexpr int kMaxImageSide = 8192;
inline constexpr int64_t kMaxImagePixels = int64_t{1} << 24;
// Focal lengths beyond a million pixels are a field of view under 0.5 degrees at 8192 pixels:
// not an RGB-D camera, most likely a unit error.
inline constexpr double kMaxFocalLengthPixels = 1e6;
// OpenCV's models stay far below this; larger values overflow eq. 2 at the image corners.
inline constexpr double kMaxDistortionMagnitude = 1e3;
// Colour and depth cameras of one sensor: centimetres apart, a generous bound.
inline constexpr double kMaxBaselineMetres = 10.0;
// Raw depth units per metre: 1000 (millimetres), 5000 (TUM); 1e6 would be micrometres.
inline constexpr double kMaxDepthUnitsPerMetre = 1e6;

// OK, or INVALID_ARGUMENT naming the first offending field with `prefix` (e.g. "calibration.")
// before it, e.g. "calibration.color.fx must be finite and in (0, 1000000]: got nan".
absl::Status CheckCamera(const PinholeCamera& camera, const std::string& prefix);
absl::Status CheckCalibration(const RgbdCalibration& calibration, const std::string& prefix = "");

}  // namespace rgbd

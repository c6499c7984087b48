// A text cache of the RGB front end's result (what the refinement and the SfM need: camera, key
// frames, the re-timed colour poses, tracks), so that measurements rerun in seconds instead of the
// front end's minutes. The format is the one of worker/sfm/sfm_tool's --save-front-end, so the
// two tools read each other's files.
#pragma once

#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "worker/features/front_end.h"

namespace rgbd {

absl::Status SaveFrontEndCache(const std::string& path, const RgbFrontEndResult& front_end);
absl::StatusOr<RgbFrontEndResult> LoadFrontEndCache(const std::string& path);

}  // namespace rgbd

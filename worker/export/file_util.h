// Internal: whole-file reads and atomic writes (temporary name, then rename) for the exporters.
#pragma once

#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace rgbd::internal {

absl::Status WriteFileAtomically(const std::string& path, const std::string& bytes);
absl::StatusOr<std::string> ReadWholeFile(const std::string& path);

}  // namespace rgbd::internal

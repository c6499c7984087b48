// Conversions between the API's messages (rgbd.v1) and the project's domain types, shared by the
// client (which declares a session's calibration) and the worker (which reads it back).
#pragma once

#include <string>

#include <nlohmann/json.hpp>

#include "absl/status/statusor.h"
#include "common/geometry/camera.h"
#include "rgbd/v1/rgbd.pb.h"

namespace rgbd::client {

v1::CameraIntrinsics ToProto(const PinholeCamera& camera);
PinholeCamera FromProto(const v1::CameraIntrinsics& camera);

v1::SensorCalibration ToProto(const RgbdCalibration& calibration);
// Fails when the message lacks a usable colour camera (size or focal length not positive) or the
// depth units are not positive; a missing depth camera defaults to the colour camera.
absl::StatusOr<RgbdCalibration> FromProto(const v1::SensorCalibration& calibration);

// The CLI's names of the job states: queued, running, succeeded, failed, canceled ("unknown" for
// UNSPECIFIED), and back (nullopt-like: UNSPECIFIED for an unknown name).
std::string JobStateName(v1::JobState state);
v1::JobState JobStateFromName(const std::string& name);
bool IsTerminal(v1::JobState state);

// The job as the CLI prints it with --json: {"job", "state", "stage", "progress", "error", ...}.
nlohmann::json JobToJson(const v1::Job& job);

}  // namespace rgbd::client

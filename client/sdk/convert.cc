#include "client/sdk/convert.h"

#include <Eigen/Geometry>

#include "common/geometry/rigid3.h"

namespace rgbd::client {

v1::CameraIntrinsics ToProto(const PinholeCamera& camera) {
  v1::CameraIntrinsics out;
  out.set_width(camera.width);
  out.set_height(camera.height);
  out.set_fx(camera.fx);
  out.set_fy(camera.fy);
  out.set_cx(camera.cx);
  out.set_cy(camera.cy);
  for (double k : camera.distortion) out.add_distortion(k);
  return out;
}

PinholeCamera FromProto(const v1::CameraIntrinsics& camera) {
  PinholeCamera out;
  out.width = camera.width();
  out.height = camera.height();
  out.fx = camera.fx();
  out.fy = camera.fy();
  out.cx = camera.cx();
  out.cy = camera.cy();
  out.distortion = {};
  for (int i = 0; i < camera.distortion_size() && i < kDistortionCoefficients; ++i) {
    out.distortion[i] = camera.distortion(i);
  }
  return out;
}

v1::SensorCalibration ToProto(const RgbdCalibration& calibration) {
  v1::SensorCalibration out;
  *out.mutable_color() = ToProto(calibration.color);
  *out.mutable_depth() = ToProto(calibration.depth);
  const Eigen::Quaterniond q(calibration.color_from_depth.rotation());
  const Eigen::Vector3d t = calibration.color_from_depth.translation();
  v1::Rigid3* pose = out.mutable_color_from_depth();
  pose->set_qw(q.w());
  pose->set_qx(q.x());
  pose->set_qy(q.y());
  pose->set_qz(q.z());
  pose->set_tx(t.x());
  pose->set_ty(t.y());
  pose->set_tz(t.z());
  out.set_depth_units_per_metre(calibration.depth_units_per_metre);
  out.set_depth_registered_to_color(calibration.depth_registered_to_color);
  for (double a : calibration.depth_to_color_affine) out.add_depth_to_color_affine(a);
  out.set_source(calibration.source);
  out.set_source_detail(calibration.source_detail);
  return out;
}

absl::StatusOr<RgbdCalibration> FromProto(const v1::SensorCalibration& calibration) {
  if (!calibration.has_color()) return absl::InvalidArgumentError("the session has no colour camera");
  RgbdCalibration out;
  out.color = FromProto(calibration.color());
  if (out.color.width <= 0 || out.color.height <= 0 || out.color.fx <= 0 || out.color.fy <= 0) {
    return absl::InvalidArgumentError("the session's colour camera is not usable: " + out.color.ToString());
  }
  out.depth = calibration.has_depth() && calibration.depth().width() > 0 ? FromProto(calibration.depth())
                                                                         : out.color;
  if (out.depth.fx <= 0 || out.depth.fy <= 0) {
    return absl::InvalidArgumentError("the session's depth camera is not usable: " + out.depth.ToString());
  }
  if (calibration.has_color_from_depth()) {
    const v1::Rigid3& pose = calibration.color_from_depth();
    Eigen::Quaterniond q(pose.qw(), pose.qx(), pose.qy(), pose.qz());
    if (q.norm() < 1e-9) q = Eigen::Quaterniond::Identity();
    out.color_from_depth = MakeRigid3d(q.normalized(), Eigen::Vector3d(pose.tx(), pose.ty(), pose.tz()));
  }
  out.depth_units_per_metre = calibration.depth_units_per_metre();
  out.source = calibration.source();
  out.source_detail = calibration.source_detail();
  if (out.depth_units_per_metre <= 0) {
    return absl::InvalidArgumentError("the session's depth_units_per_metre is not positive");
  }
  out.depth_registered_to_color = calibration.depth_registered_to_color();
  if (calibration.depth_to_color_affine_size() == 6) {
    for (int i = 0; i < 6; ++i) out.depth_to_color_affine[i] = calibration.depth_to_color_affine(i);
  } else if (calibration.depth_to_color_affine_size() != 0) {
    return absl::InvalidArgumentError("depth_to_color_affine must have 6 values");
  }
  return out;
}

std::string JobStateName(v1::JobState state) {
  switch (state) {
    case v1::JOB_STATE_QUEUED: return "queued";
    case v1::JOB_STATE_RUNNING: return "running";
    case v1::JOB_STATE_SUCCEEDED: return "succeeded";
    case v1::JOB_STATE_FAILED: return "failed";
    case v1::JOB_STATE_CANCELED: return "canceled";
    default: return "unknown";
  }
}

v1::JobState JobStateFromName(const std::string& name) {
  for (v1::JobState state : {v1::JOB_STATE_QUEUED, v1::JOB_STATE_RUNNING, v1::JOB_STATE_SUCCEEDED,
                             v1::JOB_STATE_FAILED, v1::JOB_STATE_CANCELED}) {
    if (JobStateName(state) == name) return state;
  }
  return v1::JOB_STATE_UNSPECIFIED;
}

bool IsTerminal(v1::JobState state) {
  return state == v1::JOB_STATE_SUCCEEDED || state == v1::JOB_STATE_FAILED || state == v1::JOB_STATE_CANCELED;
}

nlohmann::json JobToJson(const v1::Job& job) {
  nlohmann::json stages = nlohmann::json::array();
  for (const v1::StageProgress& stage : job.stages()) {
    stages.push_back({{"name", stage.name()}, {"fraction", stage.fraction()}, {"seconds", stage.seconds()}});
  }
  return {{"job", job.job_id()},
          {"session", job.session_id()},
          {"name", job.name()},
          {"state", JobStateName(job.state())},
          {"stage", job.stage()},
          {"stage_progress", job.stage_progress()},
          {"progress", job.progress()},
          {"error", job.error()},
          {"attempts", job.attempts()},
          {"frames", job.frames()},
          {"worker", job.worker()},
          {"created_unix_ms", job.created_unix_ms()},
          {"started_unix_ms", job.started_unix_ms()},
          {"finished_unix_ms", job.finished_unix_ms()},
          {"stages", stages}};
}

}  // namespace rgbd::client

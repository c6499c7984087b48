#include "server/api/convert.h"

#include <algorithm>
#include <cmath>
#include <iterator>
#include <tuple>

#include <nlohmann/json.hpp>

#include "absl/strings/str_cat.h"
#include "common/geometry/calibration_check.h"
#include "common/util/status_macros.h"
#include "server/auth/auth.h"

namespace rgbd::server {

namespace {

// Distortion vector lengths OpenCV accepts (cv::undistort, calibrateCamera): none, k1 k2 p1 p2,
// + k3, + k4 k5 k6 (rational), + s1..s4 (thin prism), + tau_x tau_y (tilted sensor).
constexpr int kDistortionCounts[] = {0, 4, 5, 8, 12, 14};
// The pipeline's model (eq. 2 with OpenCV's rational terms, common/geometry/camera.h) has the
// first eight.
constexpr int kModelDistortionCount = kDistortionCoefficients;
constexpr size_t kMaxTextBytes = 1024;  // name, device, calibration_ref
constexpr size_t kMaxClientKeyBytes = 256;
constexpr size_t kMaxPipelineOptionsBytes = 64 << 10;

absl::Status CheckDistortionCount(const v1::CameraIntrinsics& camera, const std::string& field) {
  const int n = camera.distortion_size();
  if (std::find(std::begin(kDistortionCounts), std::end(kDistortionCounts), n) == std::end(kDistortionCounts)) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, ".distortion must have 0, 4, 5, 8, 12 or 14 values (OpenCV's models): got ", n));
  }
  // Further coefficients would be silently ignored by the pipeline: refused unless they are 0.
  for (int i = kModelDistortionCount; i < n; ++i) {
    if (camera.distortion(i) != 0.0) {
      return absl::InvalidArgumentError(absl::StrCat(field, ".distortion[", i, "] must be 0 (got ",
                                                     camera.distortion(i),
                                                     "): the pipeline models k1, k2, p1, p2, k3, k4, k5, k6 only"));
    }
  }
  return absl::OkStatus();
}

PinholeCamera CameraFromProto(const v1::CameraIntrinsics& camera) {
  PinholeCamera out;
  out.width = camera.width();
  out.height = camera.height();
  out.fx = camera.fx();
  out.fy = camera.fy();
  out.cx = camera.cx();
  out.cy = camera.cy();
  out.distortion = {};
  for (int i = 0; i < camera.distortion_size() && i < kModelDistortionCount; ++i) {
    out.distortion[i] = camera.distortion(i);
  }
  return out;
}

}  // namespace

absl::StatusOr<RgbdCalibration> CalibrationFromProto(const v1::SensorCalibration& calib) {
  const bool has_depth = calib.has_depth() && calib.depth().width() > 0;
  RETURN_IF_ERROR(CheckDistortionCount(calib.color(), "calibration.color"));
  if (has_depth) RETURN_IF_ERROR(CheckDistortionCount(calib.depth(), "calibration.depth"));
  if (calib.depth_to_color_affine_size() != 0 && calib.depth_to_color_affine_size() != 6) {
    return absl::InvalidArgumentError(
        absl::StrCat("calibration.depth_to_color_affine must have 0 or 6 values (2x3, row-major): got ",
                     calib.depth_to_color_affine_size()));
  }
  const std::string& source = calib.source();
  if (!source.empty() && source != "file" && source != "dataset" && source != "published" && source != "fallback") {
    return absl::InvalidArgumentError(
        "calibration.source must be empty, \"file\", \"dataset\", \"published\" or \"fallback\"");
  }
  if (calib.source_detail().size() > 1024) {
    return absl::InvalidArgumentError("calibration.source_detail is longer than 1024 bytes");
  }
  RgbdCalibration out;
  out.source = source;
  out.source_detail = calib.source_detail();
  out.color = CameraFromProto(calib.color());
  out.depth = has_depth ? CameraFromProto(calib.depth()) : out.color;
  if (calib.has_color_from_depth()) {
    const v1::Rigid3& pose = calib.color_from_depth();
    // A unit quaternion (to 1e-3, what a few printed decimals give; the worker normalises it).
    // Checked here: Eigen's toRotationMatrix() assumes a unit one (qw = 2 alone gives identity).
    const Eigen::Quaterniond rotation(pose.qw(), pose.qx(), pose.qy(), pose.qz());
    constexpr double kUnitTolerance = 1e-3;
    if (!(std::abs(rotation.norm() - 1.0) <= kUnitTolerance)) {
      return absl::InvalidArgumentError(absl::StrCat(
          "calibration.color_from_depth must hold a unit quaternion (qw, qx, qy, qz): its norm is ",
          rotation.norm()));
    }
    out.color_from_depth = Rigid3d::Identity();
    out.color_from_depth.linear() = rotation.toRotationMatrix();
    out.color_from_depth.translation() = Eigen::Vector3d(pose.tx(), pose.ty(), pose.tz());
  }
  out.depth_units_per_metre = calib.depth_units_per_metre();
  out.depth_registered_to_color = calib.depth_registered_to_color();
  if (calib.depth_to_color_affine_size() == 6) {
    for (int i = 0; i < 6; ++i) out.depth_to_color_affine[i] = calib.depth_to_color_affine(i);
  }
  RETURN_IF_ERROR(CheckCalibration(out, "calibration."));
  return out;
}

absl::StatusOr<SessionRecord> SessionFromProto(const v1::CreateSessionRequest& request,
                                               int32_t max_frames_per_session, int64_t owner) {
  const auto& calib = request.calibration();
  const auto& color = calib.color();
  // A depth camera given with a width needs a valid height too (before, a depth height of 0 or
  // below passed, and every frame of such a session was then undecodable).
  const auto& depth = calib.has_depth() && calib.depth().width() > 0 ? calib.depth() : color;
  RETURN_IF_ERROR(CalibrationFromProto(calib).status());
  if (request.expected_frames() <= 0) return absl::InvalidArgumentError("expected_frames must be > 0");
  if (request.expected_frames() > max_frames_per_session) {
    return absl::ResourceExhaustedError(absl::StrCat("expected_frames ", request.expected_frames(),
                                                     " exceeds max_frames_per_session ",
                                                     max_frames_per_session));
  }
  if (request.color_codec() != v1::COLOR_CODEC_JPEG && request.color_codec() != v1::COLOR_CODEC_PNG) {
    return absl::InvalidArgumentError("color_codec must be JPEG or PNG");
  }
  if (request.depth_codec() < v1::DEPTH_CODEC_RVL || request.depth_codec() > v1::DEPTH_CODEC_PNG16) {
    return absl::InvalidArgumentError("depth_codec must be RVL, ZSTD_DELTA or PNG16");
  }
  for (const auto& [field, value, max] :
       {std::tuple<const char*, const std::string&, size_t>{"name", request.name(), kMaxTextBytes},
        {"device", request.device(), kMaxTextBytes},
        {"calibration.calibration_ref", calib.calibration_ref(), kMaxTextBytes},
        {"client_key", request.client_key(), kMaxClientKeyBytes},
        {"pipeline_options_json", request.pipeline_options_json(), kMaxPipelineOptionsBytes}}) {
    if (value.size() > max) {
      return absl::InvalidArgumentError(
          absl::StrCat(field, " is ", value.size(), " bytes long: at most ", max, " allowed"));
    }
  }
  // Handed to the worker as the job's options: a JSON object, or empty for none. Anything else
  // failed the job only once a worker had leased it, after the whole upload.
  if (!request.pipeline_options_json().empty()) {
    const nlohmann::json options = nlohmann::json::parse(request.pipeline_options_json(), nullptr, false);
    if (options.is_discarded()) return absl::InvalidArgumentError("pipeline_options_json is not valid JSON");
    if (!options.is_object()) {
      return absl::InvalidArgumentError(
          absl::StrCat("pipeline_options_json must be a JSON object, not ", options.type_name()));
    }
  }
  SessionRecord s;
  s.id = NewId("s");
  s.owner = owner;
  s.client_key = request.client_key();
  s.name = request.name();
  s.device = request.device();
  calib.SerializeToString(&s.calibration);
  s.expected_frames = request.expected_frames();
  s.color_codec = request.color_codec();
  s.depth_codec = request.depth_codec();
  s.color_width = color.width();
  s.color_height = color.height();
  s.depth_width = depth.width();
  s.depth_height = depth.height();
  s.pipeline_options_json = request.pipeline_options_json();
  s.live = request.live();
  return s;
}

grpc::Status ToGrpc(const absl::Status& status) {
  if (status.ok()) return grpc::Status::OK;
  return grpc::Status(static_cast<grpc::StatusCode>(status.code()), std::string(status.message()));
}

v1::Job ToProto(const JobRecord& job) {
  v1::Job out;
  out.set_job_id(job.id);
  out.set_session_id(job.session_id);
  out.set_name(job.name);
  out.set_state(static_cast<v1::JobState>(static_cast<int>(job.state)));
  out.set_stage(job.stage);
  out.set_stage_progress(job.stage_progress);
  out.set_progress(job.progress);
  out.set_error(job.error);
  out.set_attempts(job.attempts);
  out.set_created_unix_ms(job.created_ms);
  out.set_started_unix_ms(job.started_ms);
  out.set_finished_unix_ms(job.finished_ms);
  for (const auto& s : job.stages) {
    auto* stage = out.add_stages();
    stage->set_name(s.name);
    stage->set_fraction(s.fraction);
    stage->set_seconds(s.seconds);
  }
  out.set_worker(job.lease_owner);
  out.set_frames(job.frames);
  out.set_report_json(job.report_json);
  out.set_cancel_requested(job.cancel_requested);
  return out;
}

v1::Session ToProto(const SessionRecord& s, const SessionCounts& counts) {
  v1::Session out;
  out.set_session_id(s.id);
  out.set_name(s.name);
  out.set_device(s.device);
  out.mutable_calibration()->ParseFromString(s.calibration);
  out.set_expected_frames(s.expected_frames);
  out.set_color_codec(static_cast<v1::ColorCodec>(s.color_codec));
  out.set_depth_codec(static_cast<v1::DepthCodec>(s.depth_codec));
  out.set_pipeline_options_json(s.pipeline_options_json);
  out.set_committed(s.committed);
  out.set_job_id(s.job_id);
  out.set_stored_frames(counts.frames);
  out.set_stored_bytes(counts.bytes);
  out.set_created_unix_ms(s.created_ms);
  out.set_live(s.live);
  return out;
}

v1::Artifact ToProto(const ArtifactRecord& a) {
  v1::Artifact out;
  out.set_name(a.name);
  out.set_size(a.size);
  out.set_xxh64(a.xxh64);
  out.set_content_type(a.content_type);
  return out;
}

namespace {

// A fraction from the wire: NaN and out-of-range values become 0..1 (NaN would be stored as
// SQL NULL, or as JSON null in the stages list, which then failed to read back).
double Fraction(double v) { return v >= 0.0 ? (v <= 1.0 ? v : 1.0) : 0.0; }
double Seconds(double v) { return v >= 0.0 && v < 1e9 ? v : 0.0; }
// At most `max` bytes, cut at a UTF-8 character boundary (proto3 strings must stay valid UTF-8:
// a client would fail to parse a Job whose stage name ends in half a character).
std::string TruncateUtf8(const std::string& s, size_t max) {
  if (s.size() <= max) return s;
  size_t end = max;
  while (end > 0 && (static_cast<unsigned char>(s[end]) & 0xC0) == 0x80) --end;
  return s.substr(0, end);
}

}  // namespace

ProgressUpdate FromProto(const v1::HeartbeatRequest& request) {
  // Bounded: the stage list and names are stored with the job and sent with every status.
  constexpr int kMaxStages = 64;
  constexpr size_t kMaxName = 128;
  ProgressUpdate u;
  u.stage = TruncateUtf8(request.stage(), kMaxName);
  u.stage_progress = Fraction(request.stage_progress());
  u.progress = Fraction(request.progress());
  for (const auto& s : request.stages()) {
    if (static_cast<int>(u.stages.size()) >= kMaxStages) break;
    u.stages.push_back({TruncateUtf8(s.name(), kMaxName), Fraction(s.fraction()), Seconds(s.seconds())});
  }
  return u;
}

std::vector<v1::IndexRange> ToRanges(const std::vector<int32_t>& sorted) {
  std::vector<v1::IndexRange> out;
  for (size_t i = 0; i < sorted.size();) {
    size_t j = i + 1;
    while (j < sorted.size() && sorted[j] == sorted[j - 1] + 1) ++j;
    v1::IndexRange r;
    r.set_begin(sorted[i]);
    r.set_end(sorted[j - 1] + 1);
    out.push_back(r);
    i = j;
  }
  return out;
}

std::string JobJson(const JobRecord& job, const v1::LiveProgress* live) {
  nlohmann::json stages = nlohmann::json::array();
  for (const auto& s : job.stages) {
    stages.push_back({{"name", s.name}, {"fraction", s.fraction}, {"seconds", s.seconds}});
  }
  nlohmann::json j = {{"job", job.id},
                      {"session", job.session_id},
                      {"name", job.name},
                      {"state", JobStateName(job.state)},
                      {"stage", job.stage},
                      {"stage_progress", job.stage_progress},
                      {"progress", job.progress},
                      {"error", job.error},
                      {"attempts", job.attempts},
                      {"frames", job.frames},
                      {"worker", job.lease_owner},
                      {"cancel_requested", job.cancel_requested},
                      {"created_unix_ms", job.created_ms},
                      {"started_unix_ms", job.started_ms},
                      {"finished_unix_ms", job.finished_ms},
                      {"stages", stages}};
  if (live != nullptr) {
    j["live"] = {{"frames_received", live->frames_received()},
                 {"frames_processed", live->frames_processed()},
                 {"newest_frame_index", live->newest_frame_index()},
                 {"newest_frame_timestamp", live->newest_frame_timestamp()},
                 {"lag_seconds", live->lag_seconds()},
                 {"max_lag_seconds", live->max_lag_seconds()},
                 {"preview_sequence", live->preview_sequence()},
                 {"sequence_complete", live->sequence_complete()}};
  }
  return j.dump();
}

}  // namespace rgbd::server

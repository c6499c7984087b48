#include "server/api/convert.h"

#include <nlohmann/json.hpp>

#include "absl/strings/str_cat.h"
#include "server/auth/auth.h"

namespace rgbd::server {

absl::StatusOr<SessionRecord> SessionFromProto(const v1::CreateSessionRequest& request,
                                               int32_t max_frames_per_session, int64_t owner) {
  const auto& calib = request.calibration();
  const auto& color = calib.color();
  const auto& depth = calib.has_depth() && calib.depth().width() > 0 ? calib.depth() : color;
  auto in_range = [](int v) { return v >= 1 && v <= 16384; };
  if (!in_range(color.width()) || !in_range(color.height())) {
    return absl::InvalidArgumentError("calibration.color width and height must be in 1..16384");
  }
  // A depth camera given with a width needs a valid height too (before, a depth height of 0 or
  // below passed, and every frame of such a session was then undecodable).
  if (!in_range(depth.width()) || !in_range(depth.height())) {
    return absl::InvalidArgumentError("calibration.depth width and height must be in 1..16384");
  }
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
  if (request.client_key().size() > 256 || request.name().size() > 1024 ||
      request.device().size() > 1024 || request.pipeline_options_json().size() > 65536) {
    return absl::InvalidArgumentError("client_key, name, device or pipeline_options_json too long");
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

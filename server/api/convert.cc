#include "server/api/convert.h"

#include <nlohmann/json.hpp>

namespace rgbd::server {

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

ProgressUpdate FromProto(const v1::HeartbeatRequest& request) {
  ProgressUpdate u;
  u.stage = request.stage();
  u.stage_progress = request.stage_progress();
  u.progress = request.progress();
  for (const auto& s : request.stages()) u.stages.push_back({s.name(), s.fraction(), s.seconds()});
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

std::string JobJson(const JobRecord& job) {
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
  return j.dump();
}

}  // namespace rgbd::server

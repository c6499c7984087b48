// Conversions between the API's proto messages (rgbd.v1) and the server's domain records, and
// from absl::Status to grpc::Status. Nothing else: the services stay thin (docs/api.md).
#pragma once

#include <grpcpp/grpcpp.h>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "proto/rgbd/v1/rgbd.pb.h"
#include "server/queue/job_queue.h"
#include "server/store/metadata_store.h"

// Declared only: common/geometry/camera.h brings in Eigen, which must not follow cpp-httplib's
// <resolv.h> (its `_res` macro breaks Eigen's headers) in the files that include this one.
namespace rgbd {
struct RgbdCalibration;
}  // namespace rgbd

namespace rgbd::server {

grpc::Status ToGrpc(const absl::Status& status);
// The rgbd.v1.Job of a job record.
v1::Job ToProto(const JobRecord& job);
// The rgbd.v1.Session of a session record with its stored counts.
v1::Session ToProto(const SessionRecord& session, const SessionCounts& counts);
v1::Artifact ToProto(const ArtifactRecord& artifact);
ProgressUpdate FromProto(const v1::HeartbeatRequest& request);
// The calibration a session declares, as the pipeline will use it, after every check of
// docs/api.md ("Shared messages"): the message's shape here (0, 4, 5, 8, 12 or 14 distortion
// values, those past the fifth 0; 0 or 6 affine values; an unset depth camera or one of width 0
// is the colour camera), the values by CheckCalibration (common/geometry/calibration_check.h:
// sizes, finite positive focal lengths, principal point inside the image, a unit quaternion,
// depth units, ...). INVALID_ARGUMENT naming the field, e.g. "calibration.color.fx ...".
// Callers include common/geometry/camera.h for the result.
absl::StatusOr<RgbdCalibration> CalibrationFromProto(const v1::SensorCalibration& calibration);
// Checks a CreateSessionRequest from a client and builds the session record of `owner` (a fresh
// id; times are the store's): the calibration (CalibrationFromProto), expected_frames in
// 1..max_frames_per_session (RESOURCE_EXHAUSTED above it), known codecs, bounded string
// lengths, pipeline_options_json empty or a JSON object; INVALID_ARGUMENT naming the field
// otherwise. Fuzzed by server/fuzz/proto_request_fuzzer.cc; unit test convert_test.cc.
absl::StatusOr<SessionRecord> SessionFromProto(const v1::CreateSessionRequest& request,
                                               int32_t max_frames_per_session, int64_t owner);
// Sorted indices -> disjoint half-open ranges [begin, end).
std::vector<v1::IndexRange> ToRanges(const std::vector<int32_t>& sorted_indices);
// The JSON of a job for the HTTP gateway: job, session, name, state (queued|running|...), stage,
// stage_progress, progress, error, attempts, frames, worker, created/started/finished (unix ms),
// stages [{name, fraction, seconds}]; with `live` (a live job's worker progress, live_jobs.h) also
// live {frames_received, frames_processed, newest_frame_index, newest_frame_timestamp,
// lag_seconds, max_lag_seconds, preview_sequence, sequence_complete}.
std::string JobJson(const JobRecord& job, const v1::LiveProgress* live = nullptr);

}  // namespace rgbd::server

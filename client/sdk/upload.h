// Uploading a dataset as a capture session (docs/CONTRACT.md `rgbd upload`, issue 3).
//
// Upload() opens the dataset, checks every image's header against the calibration (so a bad
// file fails the upload before any session exists), creates (or, with the same arguments,
// re-opens) the session, asks
// the server which frame indices it already stores and streams only the others over
// Capture.StreamFrames, keeping at most `window` frames unacknowledged. Colour is JPEG (or PNG),
// depth lossless (codec::kDefaultDepthCodec, docs/benchmarks.md), every payload with its XXH64. A dropped
// stream is retried with exponential backoff, each retry asking again what is stored, so an
// acknowledged frame is never sent twice; at the end the session is committed into a job.
#pragma once

#include <chrono>
#include <cstdint>
#include <functional>
#include <string>

#include "absl/status/statusor.h"
#include "client/sdk/channel.h"
#include "common/codec/frame_codec.h"
#include "common/dataset/dataset.h"
#include "common/dataset/frame.h"
#include "rgbd/v1/rgbd.pb.h"

namespace rgbd::client {

struct UploadOptions {
  DatasetOptions dataset;            // format, every, max_frames, calibration_file
  std::string name;                  // the session's name; empty = the dataset folder's name
  std::string device = "dataset";    // the session's device string
  std::string pipeline_options_json; // sent with the job (a JSON object); empty = "{}"
  bool live = false;                 // a live session: the job starts with the first frame
  double rate_hz = 0.0;              // pace the frames at this rate (like a sensor); 0 = as fast as possible
  codec::ColorCodec color_codec = codec::ColorCodec::kJpeg;
  int jpeg_quality = 95;             // 1..100
  codec::DepthCodec depth_codec = codec::kDefaultDepthCodec;  // the codec engineer's measured default
  int window = 16;                   // most frames in flight without acknowledgement
  int encode_threads = 2;            // threads loading and compressing frames ahead of the stream
  int max_retries = 8;               // reconnections after a dropped stream before giving up
  std::chrono::milliseconds initial_backoff{200};
  std::chrono::milliseconds max_backoff{5000};
  std::chrono::milliseconds call_timeout{30000};  // deadline of each unary call
  // A full window without any acknowledgement for this long counts as a dropped stream.
  std::chrono::milliseconds ack_timeout{30000};

  bool Check(std::string* why) const;
};

struct UploadProgress {
  int total_frames = 0;         // frames of the (subsampled) dataset
  int stored_frames = 0;        // frames the server holds now (before this run + acknowledged since)
  int sent_frames = 0;          // frames written to the stream in this run
  int64_t sent_bytes = 0;       // payload bytes written in this run
  double elapsed_seconds = 0.0; // since Upload() started
};
using UploadProgressCallback = std::function<void(const UploadProgress&)>;

struct UploadResult {
  std::string session_id;
  std::string job_id;
  int total_frames = 0;
  int frames_already_stored = 0;  // stored on the server before this run started
  int frames_sent = 0;            // written to the stream by this run (including retries)
  int frames_acknowledged = 0;    // acknowledged as stored or duplicate in this run
  int64_t bytes_sent = 0;
  int retries = 0;                // reconnections after a dropped stream
  double seconds = 0.0;
  bool resumed = false;           // the session already existed (same arguments as an earlier run)
};

// The idempotency key of an upload: a hash of the dataset's absolute path and every option that
// changes what is stored, so a rerun with the same arguments resumes the same session.
std::string UploadClientKey(const std::string& dataset_path, const UploadOptions& options);

// Compresses one frame as the session declares: colour JPEG/PNG, depth lossless, with checksums.
absl::StatusOr<v1::Frame> EncodeFrame(const RgbdFrame& frame, int index, const UploadOptions& options);

absl::StatusOr<UploadResult> Upload(const Connection& connection, const std::string& dataset_path,
                                    const UploadOptions& options,
                                    const UploadProgressCallback& progress = nullptr);

}  // namespace rgbd::client

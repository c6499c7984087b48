#include "client/sdk/upload.h"

#include <algorithm>
#include <condition_variable>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <optional>
#include <set>
#include <sstream>
#include <thread>
#include <vector>

#include <fmt/format.h>

#include "client/sdk/convert.h"
#include "common/codec/frame_codec_cv.h"
#include "common/dataset/image_file.h"
#include "common/util/status_macros.h"
#include "rgbd/v1/rgbd.grpc.pb.h"

namespace rgbd::client {
namespace {

using Clock = std::chrono::steady_clock;

double SecondsSince(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

// Loads and encodes the frames of `indices` on a few threads, at most `lookahead` ahead of the
// consumer, and hands them out in order.
class FramePrefetcher {
 public:
  FramePrefetcher(const Dataset& dataset, std::vector<int> indices, const UploadOptions& options, int lookahead)
      : dataset_(dataset), indices_(std::move(indices)), options_(options), lookahead_(lookahead) {
    const int threads = std::max(1, options.encode_threads);
    for (int t = 0; t < threads; ++t) threads_.emplace_back([this] { Work(); });
  }
  ~FramePrefetcher() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      stop_ = true;
    }
    cv_.notify_all();
    for (std::thread& thread : threads_) thread.join();
  }

  // The encoded frame at position `pos` of the index list (blocks until it is ready).
  absl::StatusOr<v1::Frame> Take(size_t pos) {
    std::unique_lock<std::mutex> lock(mutex_);
    consumed_ = pos;
    cv_.notify_all();
    cv_.wait(lock, [&] { return results_.count(pos) > 0; });
    absl::StatusOr<v1::Frame> frame = std::move(results_.at(pos));
    results_.erase(pos);
    consumed_ = pos + 1;
    cv_.notify_all();
    return frame;
  }

 private:
  void Work() {
    for (;;) {
      size_t pos;
      {
        std::unique_lock<std::mutex> lock(mutex_);
        cv_.wait(lock, [&] { return stop_ || (next_ < indices_.size() && next_ < consumed_ + lookahead_); });
        if (stop_) return;
        pos = next_++;
      }
      absl::StatusOr<v1::Frame> frame = Encode(indices_[pos]);
      {
        std::lock_guard<std::mutex> lock(mutex_);
        results_.emplace(pos, std::move(frame));
      }
      cv_.notify_all();
    }
  }
  absl::StatusOr<v1::Frame> Encode(int index) {
    // This runs on the prefetch threads, where an exception would terminate `rgbd upload`
    // (SIGABRT): a file OpenCV throws on is a bad frame, reported as such.
    try {
      ASSIGN_OR_RETURN(RgbdFrame frame, dataset_.LoadFrame(index));
      return EncodeFrame(frame, index, options_);
    } catch (const std::exception& e) {
      return absl::InvalidArgumentError(fmt::format("frame {}: {}", index, e.what()));
    }
  }

  const Dataset& dataset_;
  const std::vector<int> indices_;
  const UploadOptions& options_;
  const size_t lookahead_;
  std::mutex mutex_;
  std::condition_variable cv_;
  size_t next_ = 0;
  size_t consumed_ = 0;
  bool stop_ = false;
  std::map<size_t, absl::StatusOr<v1::Frame>> results_;
  std::vector<std::thread> threads_;
};

std::string FileDigest(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return "missing";
  std::ostringstream bytes;
  bytes << in.rdbuf();
  return fmt::format("{:016x}", codec::Xxh64(bytes.str()));
}

// The indices in [0, total) that the ranges do not cover.
std::vector<int> MissingIndices(const v1::SessionStatus& status, int total) {
  std::vector<bool> stored(total, false);
  for (const v1::IndexRange& range : status.stored()) {
    for (int i = std::max(0, range.begin()); i < std::min(total, range.end()); ++i) stored[i] = true;
  }
  std::vector<int> missing;
  for (int i = 0; i < total; ++i) {
    if (!stored[i]) missing.push_back(i);
  }
  return missing;
}

struct StreamOutcome {
  absl::Status status;         // the stream's end (OK when every frame was acknowledged)
  absl::Status rejected;       // the first per-frame rejection (fatal), OK if none
  int sent = 0;
  int acknowledged = 0;
  int64_t bytes = 0;
};

}  // namespace

bool UploadOptions::Check(std::string* why) const {
  if (!dataset.Check(why)) return false;
  if (jpeg_quality < 1 || jpeg_quality > 100) {
    *why = "jpeg quality must be in 1..100";
    return false;
  }
  if (window < 1 || window > 1024) {
    *why = "window must be in 1..1024";
    return false;
  }
  if (rate_hz < 0) {
    *why = "rate must not be negative";
    return false;
  }
  if (max_retries < 0 || encode_threads < 1) {
    *why = "retries must be >= 0 and encode threads >= 1";
    return false;
  }
  if (!pipeline_options_json.empty()) {
    const nlohmann::json parsed = nlohmann::json::parse(pipeline_options_json, nullptr, false);
    if (parsed.is_discarded() || !parsed.is_object()) {
      *why = "pipeline options are not a JSON object";
      return false;
    }
  }
  return true;
}

std::string UploadClientKey(const std::string& dataset_path, const UploadOptions& options) {
  std::error_code ec;
  std::filesystem::path absolute = std::filesystem::weakly_canonical(dataset_path, ec);
  if (ec) absolute = std::filesystem::absolute(dataset_path);
  std::string canonical = fmt::format(
      "rgbd-upload-v1|{}|{}|{}|{}|{}|{}|{}|{}|{}|{}|{}|{}", absolute.string(),
      DatasetFormatName(options.dataset.format), options.dataset.every, options.dataset.max_frames,
      options.dataset.calibration_file,
      options.dataset.calibration_file.empty() ? "" : FileDigest(options.dataset.calibration_file),
      options.name, options.pipeline_options_json, options.live ? 1 : 0, static_cast<int>(options.color_codec),
      options.jpeg_quality, static_cast<int>(options.depth_codec));
  return fmt::format("{:016x}", codec::Xxh64(canonical));
}

absl::StatusOr<v1::Frame> EncodeFrame(const RgbdFrame& frame, int index, const UploadOptions& options) {
  if (frame.color.type() != CV_8UC3) return absl::InvalidArgumentError(fmt::format("frame {}: colour is not 8-bit BGR", index));
  if (frame.depth.type() != CV_16UC1) return absl::InvalidArgumentError(fmt::format("frame {}: depth is not 16-bit", index));
  v1::Frame out;
  out.set_index(index);
  out.set_color_timestamp(frame.color_timestamp);
  out.set_depth_timestamp(frame.depth_timestamp);
  ASSIGN_OR_RETURN(std::string color, codec::EncodeColor(options.color_codec, frame.color, options.jpeg_quality));
  out.set_color(std::move(color));
  ASSIGN_OR_RETURN(std::string depth, codec::EncodeDepthImage(options.depth_codec, frame.depth));
  out.set_depth(std::move(depth));
  out.set_color_xxh64(codec::Xxh64(out.color()));
  out.set_depth_xxh64(codec::Xxh64(out.depth()));
  return out;
}

absl::StatusOr<UploadResult> Upload(const Connection& connection, const std::string& dataset_path,
                                    const UploadOptions& options, const UploadProgressCallback& progress) {
  const Clock::time_point start = Clock::now();
  std::string why;
  if (!options.Check(&why)) return absl::InvalidArgumentError(why);
  // OpenCV's FileStorage (the calibration reader) throws on some malformed files instead of
  // failing (server/fuzz/findings/calibration): a bad --calibration file is the user's error,
  // reported as such, not a crash of `rgbd upload`.
  absl::StatusOr<Dataset> opened = absl::UnknownError("not opened");
  try {
    opened = Dataset::Open(dataset_path, options.dataset);
  } catch (const std::exception& e) {
    opened = absl::InvalidArgumentError(std::string("cannot read the dataset or its calibration: ") + e.what());
  }
  ASSIGN_OR_RETURN(Dataset dataset, std::move(opened));
  // Every image's header against the calibration before the session exists: a dataset with a
  // bad image (wrong size, or a header claiming 100000x100000 pixels) leaves no partial session.
  RETURN_IF_ERROR(CheckImageHeaders(dataset));
  const int total = static_cast<int>(dataset.size());
  auto stub = v1::Capture::NewStub(connection.channel());
  Backoff backoff(options.initial_backoff, options.max_backoff);
  UploadResult result;
  result.total_frames = total;

  // Unary calls retried while the server is unreachable.
  auto with_retries = [&](auto&& call) -> absl::Status {
    absl::Status status;
    for (int attempt = 0;; ++attempt) {
      status = call();
      if (status.ok() || !IsTransient(status) || attempt >= options.max_retries) return status;
      ++result.retries;
      std::this_thread::sleep_for(backoff.Next());
    }
  };

  v1::CreateSessionRequest create;
  create.set_name(options.name.empty() ? std::filesystem::path(dataset_path).lexically_normal().filename().string()
                                       : options.name);
  if (create.name().empty()) create.set_name(std::filesystem::absolute(dataset_path).parent_path().filename().string());
  create.set_device(options.device);
  *create.mutable_calibration() = ToProto(dataset.calibration());
  if (!options.dataset.calibration_file.empty()) {
    create.mutable_calibration()->set_calibration_ref(
        std::filesystem::path(options.dataset.calibration_file).filename().string() + "@" +
        FileDigest(options.dataset.calibration_file));
  }
  create.set_expected_frames(total);
  create.set_color_codec(static_cast<v1::ColorCodec>(options.color_codec));
  create.set_depth_codec(static_cast<v1::DepthCodec>(options.depth_codec));
  create.set_pipeline_options_json(options.pipeline_options_json.empty() ? "{}" : options.pipeline_options_json);
  create.set_client_key(UploadClientKey(dataset_path, options));
  create.set_live(options.live);
  v1::Session session;
  RETURN_IF_ERROR(with_retries([&] {
    auto context = connection.NewContext(options.call_timeout);
    return FromGrpc(stub->CreateSession(context.get(), create, &session));
  }));
  result.session_id = session.session_id();
  if (session.expected_frames() != 0 && session.expected_frames() != total) {
    return absl::FailedPreconditionError(fmt::format(
        "session {} expects {} frames but the dataset has {}", session.session_id(), session.expected_frames(), total));
  }

  auto get_status = [&](v1::SessionStatus* status) {
    return with_retries([&] {
      v1::GetSessionRequest request;
      request.set_session_id(result.session_id);
      auto context = connection.NewContext(options.call_timeout);
      return FromGrpc(stub->GetSession(context.get(), request, status));
    });
  };

  bool first_status = true;
  for (int stream_attempt = 0;; ++stream_attempt) {
    v1::SessionStatus status;
    RETURN_IF_ERROR(get_status(&status));
    if (status.session().committed()) {
      result.job_id = status.session().job_id();
      result.resumed = true;
      if (first_status) result.frames_already_stored = status.session().stored_frames();
      result.seconds = SecondsSince(start);
      return result;
    }
    std::vector<int> missing = MissingIndices(status, total);
    const int stored_now = total - static_cast<int>(missing.size());
    if (first_status) {
      result.frames_already_stored = stored_now;
      result.resumed = stored_now > 0;
      first_status = false;
    }
    if (missing.empty()) break;

    // One stream: a writer (this thread) and a reader of acknowledgements.
    StreamOutcome outcome;
    {
      auto context = connection.NewContext(std::chrono::milliseconds(0));
      std::shared_ptr<grpc::ClientReaderWriter<v1::Frame, v1::FrameAck>> stream(stub->StreamFrames(context.get()));
      std::mutex mutex;
      std::condition_variable cv;
      std::set<int> in_flight;
      bool reader_done = false;
      int stored_total = stored_now;
      std::thread reader([&] {
        v1::FrameAck ack;
        while (stream->Read(&ack)) {
          std::lock_guard<std::mutex> lock(mutex);
          in_flight.erase(ack.index());
          if (ack.result() == v1::FrameAck::RESULT_REJECTED) {
            if (outcome.rejected.ok()) {
              absl::Status code = FromRpcCode(ack.code(), ack.message());
              outcome.rejected = absl::Status(code.code(), fmt::format("frame {} rejected: {}", ack.index(), ack.message()));
            }
          } else {
            ++outcome.acknowledged;
            ++stored_total;
          }
          cv.notify_all();
          if (progress) {
            progress({total, stored_total, outcome.sent, outcome.bytes, SecondsSince(start)});
          }
        }
        std::lock_guard<std::mutex> lock(mutex);
        reader_done = true;
        cv.notify_all();
      });

      FramePrefetcher prefetcher(dataset, missing, options, options.window + 2 * options.encode_threads);
      const Clock::time_point stream_start = Clock::now();
      absl::Status local_error;
      bool write_failed = false;
      bool stalled = false;
      for (size_t pos = 0; pos < missing.size(); ++pos) {
        absl::StatusOr<v1::Frame> frame = prefetcher.Take(pos);
        if (!frame.ok()) {
          local_error = frame.status();
          break;
        }
        frame->set_session_id(result.session_id);
        if (options.rate_hz > 0) {
          std::this_thread::sleep_until(stream_start + std::chrono::duration_cast<Clock::duration>(
                                                           std::chrono::duration<double>(pos / options.rate_hz)));
        }
        {
          std::unique_lock<std::mutex> lock(mutex);
          // A full window with no acknowledgement for ack_timeout: the server is stuck; drop the
          // stream and retry like a dropped connection.
          const bool ready = cv.wait_for(lock, options.ack_timeout, [&] {
            return reader_done || !outcome.rejected.ok() || static_cast<int>(in_flight.size()) < options.window;
          });
          if (!ready) {
            stalled = true;
            break;
          }
          if (reader_done || !outcome.rejected.ok()) break;
          in_flight.insert(frame->index());
          ++outcome.sent;
          outcome.bytes += static_cast<int64_t>(frame->color().size() + frame->depth().size());
        }
        if (!stream->Write(*frame)) {
          write_failed = true;
          break;
        }
      }
      if (!write_failed) stream->WritesDone();
      if (!local_error.ok() || !outcome.rejected.ok() || stalled) context->TryCancel();
      reader.join();
      outcome.status = FromGrpc(stream->Finish());
      if (stalled) outcome.status = absl::DeadlineExceededError("no acknowledgement within the ack timeout");
      if (!local_error.ok()) return local_error;
    }
    result.frames_sent += outcome.sent;
    result.frames_acknowledged += outcome.acknowledged;
    result.bytes_sent += outcome.bytes;
    if (!outcome.rejected.ok()) return outcome.rejected;
    if (!outcome.status.ok() && !IsTransient(outcome.status)) {
      return absl::Status(outcome.status.code(), "frame stream failed: " + std::string(outcome.status.message()));
    }
    if (outcome.status.ok() && outcome.acknowledged == static_cast<int>(missing.size())) break;
    // The stream dropped (or ended early): back off, then ask again what is stored.
    if (stream_attempt >= options.max_retries) {
      return absl::UnavailableError(fmt::format("frame stream dropped {} times, giving up: {}", stream_attempt + 1,
                                                std::string(outcome.status.message())));
    }
    ++result.retries;
    std::this_thread::sleep_for(backoff.Next());
  }

  v1::CommitSessionResponse committed;
  absl::Status commit = with_retries([&] {
    v1::CommitSessionRequest request;
    request.set_session_id(result.session_id);
    auto context = connection.NewContext(options.call_timeout);
    return FromGrpc(stub->CommitSession(context.get(), request, &committed));
  });
  if (!commit.ok()) {
    // A commit that landed before the connection dropped: the session says so.
    v1::SessionStatus status;
    if (get_status(&status).ok() && status.session().committed()) {
      committed.set_job_id(status.session().job_id());
    } else {
      return commit;
    }
  }
  result.job_id = committed.job_id();
  result.seconds = SecondsSince(start);
  return result;
}

}  // namespace rgbd::client

#include "worker/runner/session_source.h"

#include <fmt/format.h>

#include <algorithm>
#include <filesystem>
#include <fstream>

#include "client/sdk/convert.h"
#include "common/codec/frame_codec_cv.h"
#include "common/util/status_macros.h"

namespace rgbd::runner {
namespace fs = std::filesystem;
namespace {

absl::Status WriteFile(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  out.close();
  if (!out) return absl::InternalError("cannot write " + path);
  return absl::OkStatus();
}

absl::StatusOr<std::string> ReadFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::InternalError("cannot read " + path);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

double Seconds(std::chrono::steady_clock::duration d) { return std::chrono::duration<double>(d).count(); }

}  // namespace

absl::StatusOr<std::unique_ptr<SessionFrameSource>> SessionFrameSource::Fetch(const client::Connection& connection,
                                                                              const v1::LeaseJobResponse& lease,
                                                                              const std::string& scratch_dir,
                                                                              int max_retries) {
  SessionSourceOptions options;
  options.max_retries = max_retries;
  return Open(connection, lease, scratch_dir, std::move(options));
}

absl::StatusOr<std::unique_ptr<SessionFrameSource>> SessionFrameSource::Open(const client::Connection& connection,
                                                                             const v1::LeaseJobResponse& lease,
                                                                             const std::string& scratch_dir,
                                                                             SessionSourceOptions options) {
  auto source = std::unique_ptr<SessionFrameSource>(new SessionFrameSource());
  ASSIGN_OR_RETURN(source->calibration_, client::FromProto(lease.session().calibration()));
  source->color_codec_ = lease.session().color_codec();
  source->depth_codec_ = lease.session().depth_codec();
  if (source->color_codec_ != v1::COLOR_CODEC_JPEG && source->color_codec_ != v1::COLOR_CODEC_PNG) {
    return absl::InvalidArgumentError("the session has no known colour codec");
  }
  if (source->depth_codec_ < v1::DEPTH_CODEC_RVL || source->depth_codec_ > v1::DEPTH_CODEC_PNG16) {
    return absl::InvalidArgumentError("the session has no known depth codec");
  }
  const fs::path dir = fs::path(scratch_dir) / "frames";
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) return absl::InternalError("cannot create " + dir.string() + ": " + ec.message());
  source->connection_ = &connection;
  source->lease_ = lease;
  source->options_ = std::move(options);
  source->frames_dir_ = dir.string();
  // A live session is followed even when it was committed before this lease (a worker replacing
  // one that died): the pipeline starts on the first frames while the rest download, and the job
  // still reports its live progress.
  source->live_ = lease.session().live();
  source->last_arrival_ = Clock::now();

  if (source->live_) {
    SessionFrameSource* self = source.get();
    source->follower_ = std::thread([self] { self->Finish(self->Stream()); });
    return source;
  }
  RETURN_IF_ERROR(source->Stream());
  // In index order, without duplicates (a resumed stream may repeat the last index).
  std::vector<Record>& records = source->records_;
  std::sort(records.begin(), records.end(),
            [](const Record& a, const Record& b) { return a.session_index < b.session_index; });
  if (records.empty()) return absl::InvalidArgumentError("the session has no frames");
  source->complete_ = true;
  return source;
}

SessionFrameSource::~SessionFrameSource() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    closing_ = true;
    if (context_) context_->TryCancel();
  }
  changed_.notify_all();
  if (follower_.joinable()) follower_.join();
}

absl::Status SessionFrameSource::Stream() {
  auto stub = v1::Worker::NewStub(connection_->channel());
  client::Backoff backoff(std::chrono::milliseconds(200), std::chrono::milliseconds(5000));
  for (int attempt = 0;; ++attempt) {
    v1::FetchFramesRequest request;
    request.set_job_id(lease_.job().job_id());
    request.set_lease_id(lease_.lease_id());
    {
      // Resume after the frames received without a gap (the server skips nothing it has not
      // sent in this call, so repeats are dropped in Receive()).
      std::lock_guard<std::mutex> lock(mutex_);
      if (closing_) return absl::CancelledError("the source was closed");
      int begin = 0;
      while (received_.count(begin)) ++begin;
      request.set_begin(begin);
      context_ = connection_->NewContext(std::chrono::milliseconds(0));
    }
    request.set_end(0);
    request.set_follow(live_);
    auto reader = stub->FetchFrames(context_.get(), request);
    v1::Frame frame;
    absl::Status bad;
    bool got_any = false;
    while (bad.ok() && reader->Read(&frame)) {
      bad = Receive(frame);
      got_any = true;
    }
    if (!bad.ok()) context_->TryCancel();
    absl::Status status = client::FromGrpc(reader->Finish());
    if (!bad.ok()) return bad;
    if (status.ok()) return absl::OkStatus();
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (closing_) return absl::CancelledError("the source was closed");
    }
    if (got_any) attempt = 0;  // a live stream that made progress starts counting afresh
    if (!client::IsTransient(status) || attempt >= options_.max_retries) {
      return absl::Status(status.code(), "fetching the session's frames: " + std::string(status.message()));
    }
    std::this_thread::sleep_for(backoff.Next());
  }
}

absl::Status SessionFrameSource::Receive(const v1::Frame& frame) {
  if (codec::Xxh64(frame.color()) != frame.color_xxh64() || codec::Xxh64(frame.depth()) != frame.depth_xxh64()) {
    return absl::DataLossError(
        fmt::format("frame {} of session {} fails its checksum", frame.index(), lease_.session().session_id()));
  }
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (received_.count(frame.index())) return absl::OkStatus();  // a resumed stream's repeat
  }
  Record record;
  record.session_index = frame.index();
  record.color_timestamp = frame.color_timestamp();
  record.depth_timestamp = frame.depth_timestamp();
  record.color_path = (fs::path(frames_dir_) / fmt::format("{:08d}.color", frame.index())).string();
  record.depth_path = (fs::path(frames_dir_) / fmt::format("{:08d}.depth", frame.index())).string();
  RETURN_IF_ERROR(WriteFile(record.color_path, frame.color()));
  RETURN_IF_ERROR(WriteFile(record.depth_path, frame.depth()));
  {
    std::lock_guard<std::mutex> lock(mutex_);
    record.arrived = Clock::now();
    last_arrival_ = record.arrived;
    bytes_ += static_cast<int64_t>(frame.color().size() + frame.depth().size());
    received_.insert(frame.index());
    records_.push_back(std::move(record));
  }
  changed_.notify_all();
  return absl::OkStatus();
}

void SessionFrameSource::Finish(absl::Status status) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    complete_ = true;
    status_ = std::move(status);
    if (status_.ok() && records_.empty()) status_ = absl::InvalidArgumentError("the session has no frames");
  }
  changed_.notify_all();
}

size_t SessionFrameSource::size() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return records_.size();
}

absl::StatusOr<bool> SessionFrameSource::WaitForFrame(size_t index) {
  std::unique_lock<std::mutex> lock(mutex_);
  for (;;) {
    if (index < records_.size()) return true;
    if (complete_) {
      if (!status_.ok()) return status_;
      return false;
    }
    lock.unlock();
    const bool stop = options_.stop && options_.stop();
    lock.lock();
    if (stop) return absl::CancelledError("stopped while waiting for the next frame");
    const auto idle = Clock::now() - last_arrival_;
    if (options_.live_idle_timeout.count() > 0 && idle > options_.live_idle_timeout) {
      return absl::FailedPreconditionError(
          fmt::format("the live session got no frame for {:.0f} s and was not committed (the capture client did not "
                      "come back)",
                      Seconds(idle)));
    }
    // Short waits: the stop hook and the idle timeout are polled in between.
    changed_.wait_for(lock, std::chrono::milliseconds(100));
  }
}

absl::StatusOr<RgbdFrame> SessionFrameSource::LoadFrame(size_t index) {
  Record record;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (index >= records_.size()) return absl::OutOfRangeError(fmt::format("frame {} of {}", index, records_.size()));
    record = records_[index];
  }
  ASSIGN_OR_RETURN(std::string color_bytes, ReadFile(record.color_path));
  ASSIGN_OR_RETURN(std::string depth_bytes, ReadFile(record.depth_path));
  RgbdFrame frame;
  frame.index = static_cast<int>(index);
  frame.color_timestamp = record.color_timestamp;
  frame.depth_timestamp = record.depth_timestamp;
  auto color = codec::DecodeColor(static_cast<codec::ColorCodec>(color_codec_), color_bytes, calibration_.color.width,
                                  calibration_.color.height);
  if (!color.ok()) {
    return absl::DataLossError(
        fmt::format("frame {}: colour: {}", record.session_index, std::string(color.status().message())));
  }
  auto depth = codec::DecodeDepthImage(static_cast<codec::DepthCodec>(depth_codec_), depth_bytes,
                                       calibration_.depth.width, calibration_.depth.height);
  if (!depth.ok()) {
    return absl::DataLossError(
        fmt::format("frame {}: depth: {}", record.session_index, std::string(depth.status().message())));
  }
  frame.color = *std::move(color);
  frame.depth = *std::move(depth);
  return frame;
}

void SessionFrameSource::MarkProcessed(size_t frames) {
  std::lock_guard<std::mutex> lock(mutex_);
  frames = std::min(frames, records_.size());
  const Clock::time_point now = Clock::now();
  for (; processed_ < frames; ++processed_) latencies_.push_back(Seconds(now - records_[processed_].arrived));
}

LiveSourceStats SessionFrameSource::Stats() const {
  std::lock_guard<std::mutex> lock(mutex_);
  LiveSourceStats stats;
  stats.frames_received = static_cast<int>(records_.size());
  stats.frames_processed = static_cast<int>(processed_);
  if (processed_ > 0) {
    stats.newest_processed_index = records_[processed_ - 1].session_index;
    stats.newest_processed_timestamp = records_[processed_ - 1].color_timestamp;
  }
  if (processed_ < records_.size()) stats.lag_seconds = Seconds(Clock::now() - records_[processed_].arrived);
  for (double latency : latencies_) stats.max_lag_seconds = std::max(stats.max_lag_seconds, latency);
  stats.complete = complete_ && status_.ok();
  return stats;
}

std::vector<double> SessionFrameSource::Latencies() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return latencies_;
}

int64_t SessionFrameSource::bytes() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return bytes_;
}

}  // namespace rgbd::runner

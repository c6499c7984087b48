#include "worker/runner/session_source.h"

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <thread>

#include <fmt/format.h>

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

}  // namespace

absl::StatusOr<std::unique_ptr<SessionFrameSource>> SessionFrameSource::Fetch(const client::Connection& connection,
                                                                              const v1::LeaseJobResponse& lease,
                                                                              const std::string& scratch_dir,
                                                                              int max_retries) {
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

  auto stub = v1::Worker::NewStub(connection.channel());
  client::Backoff backoff(std::chrono::milliseconds(200), std::chrono::milliseconds(5000));
  int next_begin = 0;
  for (int attempt = 0;; ++attempt) {
    v1::FetchFramesRequest request;
    request.set_job_id(lease.job().job_id());
    request.set_lease_id(lease.lease_id());
    request.set_begin(next_begin);
    request.set_end(0);
    request.set_follow(lease.session().live());
    auto context = connection.NewContext(std::chrono::milliseconds(0));
    auto reader = stub->FetchFrames(context.get(), request);
    v1::Frame frame;
    absl::Status bad;
    while (reader->Read(&frame)) {
      if (codec::Xxh64(frame.color()) != frame.color_xxh64() || codec::Xxh64(frame.depth()) != frame.depth_xxh64()) {
        bad = absl::DataLossError(fmt::format("frame {} of session {} fails its checksum", frame.index(),
                                              lease.session().session_id()));
        break;
      }
      Record record;
      record.session_index = frame.index();
      record.color_timestamp = frame.color_timestamp();
      record.depth_timestamp = frame.depth_timestamp();
      record.color_path = (dir / fmt::format("{:08d}.color", frame.index())).string();
      record.depth_path = (dir / fmt::format("{:08d}.depth", frame.index())).string();
      bad = WriteFile(record.color_path, frame.color());
      if (bad.ok()) bad = WriteFile(record.depth_path, frame.depth());
      if (!bad.ok()) break;
      source->bytes_ += static_cast<int64_t>(frame.color().size() + frame.depth().size());
      next_begin = std::max(next_begin, frame.index() + 1);
      source->records_.push_back(std::move(record));
    }
    if (!bad.ok()) {
      context->TryCancel();
      reader->Finish();
      return bad;
    }
    absl::Status status = client::FromGrpc(reader->Finish());
    if (status.ok()) break;
    if (!client::IsTransient(status) || attempt >= max_retries) {
      return absl::Status(status.code(), "fetching the session's frames: " + std::string(status.message()));
    }
    std::this_thread::sleep_for(backoff.Next());
  }
  // In index order, without duplicates (a resumed stream may repeat the last index).
  std::sort(source->records_.begin(), source->records_.end(),
            [](const Record& a, const Record& b) { return a.session_index < b.session_index; });
  source->records_.erase(std::unique(source->records_.begin(), source->records_.end(),
                                     [](const Record& a, const Record& b) { return a.session_index == b.session_index; }),
                         source->records_.end());
  if (source->records_.empty()) return absl::InvalidArgumentError("the session has no frames");
  return source;
}

absl::StatusOr<RgbdFrame> SessionFrameSource::LoadFrame(size_t index) {
  if (index >= records_.size()) return absl::OutOfRangeError(fmt::format("frame {} of {}", index, records_.size()));
  const Record& record = records_[index];
  ASSIGN_OR_RETURN(std::string color_bytes, ReadFile(record.color_path));
  ASSIGN_OR_RETURN(std::string depth_bytes, ReadFile(record.depth_path));
  RgbdFrame frame;
  frame.index = static_cast<int>(index);
  frame.color_timestamp = record.color_timestamp;
  frame.depth_timestamp = record.depth_timestamp;
  auto color = codec::DecodeColor(static_cast<codec::ColorCodec>(color_codec_), color_bytes, calibration_.color.width,
                                  calibration_.color.height);
  if (!color.ok()) {
    return absl::DataLossError(fmt::format("frame {}: colour: {}", record.session_index, std::string(color.status().message())));
  }
  auto depth = codec::DecodeDepthImage(static_cast<codec::DepthCodec>(depth_codec_), depth_bytes,
                                       calibration_.depth.width, calibration_.depth.height);
  if (!depth.ok()) {
    return absl::DataLossError(fmt::format("frame {}: depth: {}", record.session_index, std::string(depth.status().message())));
  }
  frame.color = *std::move(color);
  frame.depth = *std::move(depth);
  return frame;
}

}  // namespace rgbd::runner

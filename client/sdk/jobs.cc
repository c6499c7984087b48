#include "client/sdk/jobs.h"

#include <filesystem>
#include <fstream>
#include <thread>

#include <fmt/format.h>
#include <xxhash.h>

#include "client/sdk/convert.h"
#include "common/util/status_macros.h"

namespace rgbd::client {
namespace fs = std::filesystem;

bool FetchOptions::Check(std::string* why) const {
  if (max_retries < 0) {
    *why = "retries must be >= 0";
    return false;
  }
  return true;
}

absl::StatusOr<uint64_t> FileXxh64(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError("cannot read " + path);
  XXH64_state_t* state = XXH64_createState();
  XXH64_reset(state, 0);
  std::vector<char> buffer(1 << 20);
  while (in) {
    in.read(buffer.data(), static_cast<std::streamsize>(buffer.size()));
    if (in.gcount() > 0) XXH64_update(state, buffer.data(), static_cast<size_t>(in.gcount()));
  }
  const uint64_t hash = XXH64_digest(state);
  XXH64_freeState(state);
  return hash;
}

JobsClient::JobsClient(const Connection& connection, std::chrono::milliseconds call_timeout)
    : connection_(connection),
      call_timeout_(call_timeout),
      stub_(v1::Jobs::NewStub(connection.channel())),
      capture_(v1::Capture::NewStub(connection.channel())) {}

absl::StatusOr<v1::Job> JobsClient::GetJob(const std::string& job_id) const {
  v1::GetJobRequest request;
  request.set_job_id(job_id);
  v1::Job job;
  auto context = connection_.NewContext(call_timeout_);
  RETURN_IF_ERROR(FromGrpc(stub_->GetJob(context.get(), request, &job)));
  return job;
}

absl::StatusOr<std::vector<v1::Job>> JobsClient::ListJobs(int limit, v1::JobState state) const {
  v1::ListJobsRequest request;
  request.set_limit(limit);
  request.set_state(state);
  v1::ListJobsResponse response;
  auto context = connection_.NewContext(call_timeout_);
  RETURN_IF_ERROR(FromGrpc(stub_->ListJobs(context.get(), request, &response)));
  return std::vector<v1::Job>(response.jobs().begin(), response.jobs().end());
}

absl::StatusOr<v1::Job> JobsClient::CancelJob(const std::string& job_id) const {
  v1::CancelJobRequest request;
  request.set_job_id(job_id);
  v1::Job job;
  auto context = connection_.NewContext(call_timeout_);
  RETURN_IF_ERROR(FromGrpc(stub_->CancelJob(context.get(), request, &job)));
  return job;
}

absl::StatusOr<v1::DeleteResponse> JobsClient::DeleteJob(const std::string& job_id) const {
  v1::DeleteJobRequest request;
  request.set_job_id(job_id);
  v1::DeleteResponse response;
  auto context = connection_.NewContext(call_timeout_);
  RETURN_IF_ERROR(FromGrpc(stub_->DeleteJob(context.get(), request, &response)));
  return response;
}

absl::StatusOr<v1::DeleteResponse> JobsClient::DeleteSession(const std::string& session_id) const {
  v1::DeleteSessionRequest request;
  request.set_session_id(session_id);
  v1::DeleteResponse response;
  auto context = connection_.NewContext(call_timeout_);
  RETURN_IF_ERROR(FromGrpc(capture_->DeleteSession(context.get(), request, &response)));
  return response;
}

absl::StatusOr<std::vector<v1::Artifact>> JobsClient::ListArtifacts(const std::string& job_id) const {
  v1::ListArtifactsRequest request;
  request.set_job_id(job_id);
  v1::ListArtifactsResponse response;
  auto context = connection_.NewContext(call_timeout_);
  RETURN_IF_ERROR(FromGrpc(stub_->ListArtifacts(context.get(), request, &response)));
  return std::vector<v1::Artifact>(response.artifacts().begin(), response.artifacts().end());
}

absl::StatusOr<v1::Job> JobsClient::WatchJob(const std::string& job_id,
                                             const std::function<bool(const v1::Job&)>& on_update,
                                             int max_retries) const {
  Backoff backoff(std::chrono::milliseconds(200), std::chrono::milliseconds(5000));
  v1::Job last;
  bool seen = false;
  for (int failures = 0;;) {
    v1::WatchJobRequest request;
    request.set_job_id(job_id);
    auto context = connection_.NewContext(std::chrono::milliseconds(0));
    auto reader = stub_->WatchJob(context.get(), request);
    v1::Job job;
    bool got_any = false;
    while (reader->Read(&job)) {
      got_any = true;
      seen = true;
      last = job;
      if (on_update && !on_update(job)) {
        context->TryCancel();
        reader->Finish();
        return last;
      }
      if (IsTerminal(job.state())) {
        context->TryCancel();
        reader->Finish();
        return last;
      }
    }
    absl::Status status = FromGrpc(reader->Finish());
    if (got_any) failures = 0;
    if (!status.ok() && !IsTransient(status)) return status;
    if (status.ok() && seen && IsTerminal(last.state())) return last;
    // The stream ended without a final state (server restart, dropped connection): re-open it.
    if (++failures > max_retries) {
      return status.ok() ? absl::UnavailableError("the watch stream ended before the job did") : status;
    }
    std::this_thread::sleep_for(backoff.Next());
  }
}

absl::StatusOr<FetchResult> JobsClient::Fetch(const std::string& job_id, const std::string& dir,
                                              const FetchOptions& options,
                                              const FetchProgressCallback& progress) const {
  std::string why;
  if (!options.Check(&why)) return absl::InvalidArgumentError(why);
  ASSIGN_OR_RETURN(std::vector<v1::Artifact> artifacts, ListArtifacts(job_id));
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) return absl::PermissionDeniedError("cannot create " + dir + ": " + ec.message());
  FetchResult result;
  for (const v1::Artifact& artifact : artifacts) {
    if (!options.only.empty() &&
        std::find(options.only.begin(), options.only.end(), artifact.name()) == options.only.end()) {
      continue;
    }
    const std::string& name = artifact.name();
    if (name.empty() || name.find('/') != std::string::npos || name.find('\\') != std::string::npos ||
        name == "." || name == ".." || name[0] == '.') {
      return absl::InvalidArgumentError("the server listed an unsafe artifact name '" + name + "'");
    }
    FetchedArtifact fetched;
    fetched.name = name;
    fetched.path = (fs::path(dir) / name).string();
    fetched.size = artifact.size();
    fetched.xxh64 = artifact.xxh64();
    // Already there and complete?
    if (fs::exists(fetched.path, ec) && static_cast<int64_t>(fs::file_size(fetched.path, ec)) == artifact.size()) {
      absl::StatusOr<uint64_t> hash = FileXxh64(fetched.path);
      if (hash.ok() && *hash == artifact.xxh64()) {
        result.artifacts.push_back(fetched);
        continue;
      }
    }
    const std::string part = (fs::path(dir) / ("." + name + ".part")).string();
    Backoff backoff(options.initial_backoff, options.max_backoff);
    for (int attempt = 0;; ++attempt) {
      int64_t offset = fs::exists(part, ec) ? static_cast<int64_t>(fs::file_size(part, ec)) : 0;
      if (offset > artifact.size()) {
        fs::remove(part, ec);
        offset = 0;
      }
      absl::Status status;
      if (offset < artifact.size() || artifact.size() == 0) {
        std::ofstream out(part, std::ios::binary | std::ios::app);
        if (!out) return absl::PermissionDeniedError("cannot write " + part);
        v1::FetchArtifactRequest request;
        request.set_job_id(job_id);
        request.set_name(name);
        request.set_offset(offset);
        auto context = connection_.NewContext(std::chrono::milliseconds(0));
        auto reader = stub_->FetchArtifact(context.get(), request);
        v1::ArtifactChunk chunk;
        while (reader->Read(&chunk)) {
          if (chunk.offset() != offset) {
            context->TryCancel();
            reader->Finish();
            return absl::DataLossError(
                fmt::format("{}: chunk at offset {} where {} was expected", name, chunk.offset(), offset));
          }
          out.write(chunk.data().data(), static_cast<std::streamsize>(chunk.data().size()));
          offset += static_cast<int64_t>(chunk.data().size());
          fetched.bytes_downloaded += static_cast<int64_t>(chunk.data().size());
          if (progress) progress(name, offset, artifact.size());
        }
        out.flush();
        if (!out) return absl::DataLossError("write to " + part + " failed");
        status = FromGrpc(reader->Finish());
      }
      if (status.ok()) break;
      if (!IsTransient(status) || attempt >= options.max_retries) {
        return absl::Status(status.code(), fmt::format("fetching {}: {}", name, std::string(status.message())));
      }
      ++result.retries;
      std::this_thread::sleep_for(backoff.Next());
    }
    const int64_t size = static_cast<int64_t>(fs::file_size(part, ec));
    ASSIGN_OR_RETURN(uint64_t hash, FileXxh64(part));
    if (size != artifact.size() || hash != artifact.xxh64()) {
      fs::remove(part, ec);
      return absl::DataLossError(fmt::format("{}: downloaded {} bytes with xxh64 {:016x}, expected {} bytes {:016x}",
                                             name, size, hash, artifact.size(), artifact.xxh64()));
    }
    fs::rename(part, fetched.path, ec);
    if (ec) return absl::PermissionDeniedError("cannot rename " + part + ": " + ec.message());
    result.artifacts.push_back(fetched);
  }
  return result;
}

}  // namespace rgbd::client

// The job calls of the client (docs/CONTRACT.md `rgbd status|watch|list|cancel|fetch`, issue 4):
// thin wrappers over the Jobs service that turn gRPC statuses into absl ones, plus Fetch, which
// downloads every artifact of a job into a folder, resumably and verified.
#pragma once

#include <chrono>
#include <functional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "client/sdk/channel.h"
#include "rgbd/v1/rgbd.grpc.pb.h"

namespace rgbd::client {

struct FetchOptions {
  int max_retries = 8;  // reconnections (each resuming at the bytes already written) per artifact
  std::chrono::milliseconds initial_backoff{200};
  std::chrono::milliseconds max_backoff{5000};
  std::vector<std::string> only;  // fetch only these artifact names; empty = all

  bool Check(std::string* why) const;
};

struct FetchedArtifact {
  std::string name;
  std::string path;         // where it was written
  int64_t size = 0;
  uint64_t xxh64 = 0;
  int64_t bytes_downloaded = 0;  // by this call (0 when the file was already complete)
};

struct FetchResult {
  std::vector<FetchedArtifact> artifacts;
  int retries = 0;
};

// Called as bytes arrive: the artifact, its bytes so far and its size.
using FetchProgressCallback = std::function<void(const std::string& name, int64_t done, int64_t total)>;

class JobsClient {
 public:
  explicit JobsClient(const Connection& connection, std::chrono::milliseconds call_timeout = std::chrono::seconds(30));

  absl::StatusOr<v1::Job> GetJob(const std::string& job_id) const;
  absl::StatusOr<std::vector<v1::Job>> ListJobs(int limit = 100, v1::JobState state = v1::JOB_STATE_UNSPECIFIED) const;
  absl::StatusOr<v1::Job> CancelJob(const std::string& job_id) const;
  absl::StatusOr<std::vector<v1::Artifact>> ListArtifacts(const std::string& job_id) const;
  // `rgbd delete`: removes the job (canceled first when active) or the session, each with the
  // other, the frames and the artifacts, and frees the token's quota (docs/api.md, "Deleting").
  absl::StatusOr<v1::DeleteResponse> DeleteJob(const std::string& job_id) const;
  absl::StatusOr<v1::DeleteResponse> DeleteSession(const std::string& session_id) const;

  // Follows the job until it ends, calling `on_update` with every version the server sends
  // (returning false stops watching early). Returns the last version seen. A dropped stream is
  // re-opened (up to `max_retries` times in a row, with backoff).
  absl::StatusOr<v1::Job> WatchJob(const std::string& job_id, const std::function<bool(const v1::Job&)>& on_update,
                                   int max_retries = 8) const;

  // Writes every artifact of the job into `dir` (created if needed). Each is downloaded to
  // `dir/.<name>.part`, resuming from that file's size after an interruption, checked against the
  // listed size and XXH64, then renamed to `dir/<name>`. A file already complete in `dir` (size
  // and checksum equal) is not downloaded again.
  absl::StatusOr<FetchResult> Fetch(const std::string& job_id, const std::string& dir, const FetchOptions& options = {},
                                    const FetchProgressCallback& progress = nullptr) const;

 private:
  const Connection& connection_;
  std::chrono::milliseconds call_timeout_;
  std::unique_ptr<v1::Jobs::Stub> stub_;
  std::unique_ptr<v1::Capture::Stub> capture_;  // DeleteSession
};

// XXH64 of a file's content (streamed), or an error when it cannot be read.
absl::StatusOr<uint64_t> FileXxh64(const std::string& path);

}  // namespace rgbd::client

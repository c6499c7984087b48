// Durable storage of immutable byte blobs (frame payloads, artifacts) addressed by a key such as
// "frames/<session>/000012-<hash>.bin".
//
// Durability: Put() writes a temporary file, fsyncs it, renames it into place and fsyncs the
// directory, so when Put() returns OK the blob survives a crash or power loss; a crash mid-Put
// leaves at most a temporary file that RemoveTemporaries() deletes.
//
// Thread safety: all methods may be called concurrently; concurrent Puts of the same key must
// carry the same content.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace rgbd::server {

// A blob being written in pieces (artifact uploads); nothing is visible until Commit().
class BlobWriter {
 public:
  virtual ~BlobWriter() = default;
  virtual absl::Status Append(std::string_view bytes) = 0;
  virtual int64_t size() const = 0;
  // Makes the blob durable under its key. Destroying an uncommitted writer discards it.
  virtual absl::Status Commit() = 0;
};

class BlobStore {
 public:
  virtual ~BlobStore() = default;
  // Writes `bytes` under `key` durably (replacing any blob of that key).
  virtual absl::Status Put(const std::string& key, std::string_view bytes) = 0;
  virtual absl::StatusOr<std::unique_ptr<BlobWriter>> NewWriter(const std::string& key) = 0;
  // Reads `length` bytes from `offset` (length < 0: to the end).
  virtual absl::StatusOr<std::string> Read(const std::string& key, int64_t offset = 0,
                                           int64_t length = -1) = 0;
  virtual absl::StatusOr<int64_t> Size(const std::string& key) = 0;
  virtual absl::Status Delete(const std::string& key) = 0;
  // Deletes every committed blob under the folder `prefix` (e.g. "frames/<session>/") and then
  // the folders left empty; a temporary file of a write in progress stays (its writer or the
  // next start removes it). Returns how many blobs went. Stops at the first failure.
  virtual absl::StatusOr<int> DeleteAll(const std::string& prefix) = 0;
  // Every committed key under `prefix` (a folder such as "frames/"), for garbage collection.
  virtual absl::StatusOr<std::vector<std::string>> List(const std::string& prefix) = 0;
  // Deletes temporary files left by a crash. Returns how many were removed.
  virtual int RemoveTemporaries() = 0;
  // The file holding `key` when the backend is a file system (for zero-copy serving), else "".
  virtual std::string LocalPath(const std::string& key) = 0;
  // OK when a write of `bytes` more may start now: under max_data_bytes, above min_free_bytes,
  // and (bytes == 0, the readiness probe) a file can be created in the store's directory.
  virtual absl::Status CheckWritable(int64_t bytes) = 0;
  // Bytes of the committed blobs (what max_data_bytes bounds).
  virtual int64_t used_bytes() const = 0;
};

// Where a full or unwritable disk is caught before it damages anything (docs/operations.md).
// Every refusal is RESOURCE_EXHAUSTED (no space: ENOSPC, EDQUOT, a limit below) or UNAVAILABLE
// (not writable: EACCES, EROFS, EIO) with the store's directory and the reason in the message;
// a failed write leaves only its temporary file, which is removed, never a committed blob.
struct BlobStoreOptions {
  int64_t max_data_bytes = 0;         // quota on the committed blobs' bytes (0 = none)
  int64_t min_free_bytes = 64 << 20;  // refuse writes that would leave less free (statvfs; 0 = off)
  // Fault injection for tests: called before each create, write, fsync and unlink of a blob
  // file with the operation ("create", "write", "fsync", "unlink") and the file; a non-zero
  // errno makes that call fail as if the kernel had returned it (ENOSPC: disk full, EACCES:
  // unwritable directory; an unlink failing mid-deletion stands for a crash between the steps).
  std::function<int(std::string_view op, const std::string& path)> fault;
};

// Files under `root` (created when missing).
absl::StatusOr<std::unique_ptr<BlobStore>> NewFileBlobStore(const std::string& root,
                                                            BlobStoreOptions options = {});

}  // namespace rgbd::server

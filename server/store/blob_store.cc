#include "server/store/blob_store.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <sys/statvfs.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <random>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "common/util/status_macros.h"

namespace rgbd::server {
namespace {

namespace fs = std::filesystem;

constexpr absl::string_view kTempSuffix = ".tmp";

// The status of a failed system call on a blob file: no space is RESOURCE_EXHAUSTED, anything
// else (unwritable directory, I/O error) UNAVAILABLE; both name the file and say "disk".
absl::Status ErrnoStatus(int e, std::string_view what, const std::string& path) {
  std::string message = absl::StrCat("blob store disk: ", std::string(what), " ", path, ": ",
                                     std::strerror(e));
  if (e == ENOSPC || e == EDQUOT) return absl::ResourceExhaustedError(message);
  return absl::UnavailableError(message);
}

absl::Status Errno(std::string_view what, const std::string& path) {
  return ErrnoStatus(errno, what, path);
}

absl::Status FsyncPath(const std::string& path, int flags) {
  int fd = ::open(path.c_str(), flags | O_CLOEXEC);
  if (fd < 0) return Errno("open", path);
  int rc = ::fsync(fd);
  ::close(fd);
  if (rc != 0) return Errno("fsync", path);
  return absl::OkStatus();
}

bool ValidKey(const std::string& key) {
  if (key.empty() || key.front() == '/' || absl::StrContains(key, "..") ||
      absl::EndsWith(key, kTempSuffix)) {
    return false;
  }
  for (char c : key) {
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '/' || c == '.' || c == '_' ||
          c == '-')) {
      return false;
    }
  }
  return true;
}

class FileBlobStore;

// A blob being written to its temporary file; the store checks each append against its limits
// and counts the bytes once the rename made them a committed blob.
class FileBlobWriter : public BlobWriter {
 public:
  FileBlobWriter(FileBlobStore* store, int fd, std::string temp, std::string final_path)
      : store_(store), fd_(fd), temp_(std::move(temp)), final_(std::move(final_path)) {}
  ~FileBlobWriter() override {
    if (fd_ >= 0) ::close(fd_);
    if (!committed_) ::unlink(temp_.c_str());
  }
  absl::Status Append(std::string_view bytes) override;
  int64_t size() const override { return size_; }
  absl::Status Commit() override;

 private:
  FileBlobStore* store_;
  int fd_;
  std::string temp_;
  std::string final_;
  int64_t size_ = 0;
  bool committed_ = false;
};

class FileBlobStore : public BlobStore {
 public:
  FileBlobStore(std::string root, BlobStoreOptions options)
      : root_(std::move(root)), options_(std::move(options)) {
    std::random_device rd;
    salt_ = (static_cast<uint64_t>(rd()) << 32) ^ rd();
    used_ = ScanUsedBytes();
  }

  // errno of the fault hook for `op` on `path` (0: no fault injected).
  int Fault(std::string_view op, const std::string& path) const {
    return options_.fault ? options_.fault(op, path) : 0;
  }

  absl::Status CheckWritable(int64_t bytes) override {
    RETURN_IF_ERROR(CheckLimits(0, bytes));
    if (bytes == 0) {
      // Readiness: a file can be created and removed where the blobs live.
      std::string probe = absl::StrCat(root_, "/.probe.", salt_, "-", counter_++, kTempSuffix);
      if (int e = Fault("create", probe)) return ErrnoStatus(e, "create", probe);
      int fd = ::open(probe.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0600);
      if (fd < 0) return Errno("create", probe);
      ::close(fd);
      ::unlink(probe.c_str());
    }
    return absl::OkStatus();
  }

  // max_data_bytes and min_free_bytes for `more` bytes on top of `pending` ones already in an
  // uncommitted temporary file (on the disk already, not yet counted as a blob).
  absl::Status CheckLimits(int64_t pending, int64_t more) const {
    const int64_t used = used_.load();
    if (options_.max_data_bytes > 0 && used + pending + more > options_.max_data_bytes) {
      return absl::ResourceExhaustedError(absl::StrCat(
          "blob store disk: ", root_, " holds ", used, " bytes; ", pending + more,
          " more would pass max_data_bytes ", options_.max_data_bytes));
    }
    if (options_.min_free_bytes > 0) {
      struct statvfs fs_stat;
      if (::statvfs(root_.c_str(), &fs_stat) != 0) return Errno("statvfs", root_);
      const int64_t free_bytes =
          static_cast<int64_t>(fs_stat.f_bavail) * static_cast<int64_t>(fs_stat.f_frsize);
      if (free_bytes - more < options_.min_free_bytes) {
        return absl::ResourceExhaustedError(absl::StrCat(
            "blob store disk: ", root_, " has ", free_bytes, " bytes free; ", more,
            " more would leave less than min_free_bytes ", options_.min_free_bytes));
      }
    }
    return absl::OkStatus();
  }

  int64_t used_bytes() const override { return used_.load(); }
  void AddUsed(int64_t delta) { used_ += delta; }

  // write(2) of the whole buffer, through the fault hook.
  absl::Status WriteAll(int fd, std::string_view bytes, const std::string& path) const {
    if (int e = Fault("write", path)) return ErrnoStatus(e, "write", path);
    while (!bytes.empty()) {
      ssize_t n = ::write(fd, bytes.data(), bytes.size());
      if (n < 0) {
        if (errno == EINTR) continue;
        return Errno("write", path);
      }
      bytes.remove_prefix(static_cast<size_t>(n));
    }
    return absl::OkStatus();
  }

  absl::Status Put(const std::string& key, std::string_view bytes) override {
    ASSIGN_OR_RETURN(auto writer, NewWriter(key));
    RETURN_IF_ERROR(writer->Append(bytes));
    return writer->Commit();
  }

  absl::StatusOr<std::unique_ptr<BlobWriter>> NewWriter(const std::string& key) override {
    if (!ValidKey(key)) return absl::InvalidArgumentError(absl::StrCat("bad blob key ", key));
    std::string final_path = Path(key);
    std::string dir = fs::path(final_path).parent_path().string();
    std::error_code ec;
    if (!fs::is_directory(dir, ec)) {
      fs::create_directories(dir, ec);
      if (ec) return ErrnoStatus(ec.value(), "mkdir", dir);
      // Make the new directory entries durable too.
      for (fs::path p = dir; p.string().size() > root_.size(); p = p.parent_path()) {
        (void)FsyncPath(p.parent_path().string(), O_RDONLY | O_DIRECTORY);
      }
    }
    std::string temp = absl::StrCat(final_path, ".", salt_, "-", counter_++, kTempSuffix);
    if (int e = Fault("create", temp)) return ErrnoStatus(e, "create", temp);
    int fd = ::open(temp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (fd < 0) return Errno("create", temp);
    return std::unique_ptr<BlobWriter>(new FileBlobWriter(this, fd, temp, final_path));
  }

  absl::StatusOr<std::string> Read(const std::string& key, int64_t offset,
                                   int64_t length) override {
    if (!ValidKey(key)) return absl::InvalidArgumentError(absl::StrCat("bad blob key ", key));
    std::string path = Path(key);
    int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd < 0) {
      if (errno == ENOENT) return absl::NotFoundError(absl::StrCat("no blob ", key));
      return Errno("open", path);
    }
    off_t size = ::lseek(fd, 0, SEEK_END);
    if (offset < 0 || offset > size) {
      ::close(fd);
      return absl::OutOfRangeError(absl::StrCat("offset ", offset, " beyond ", size));
    }
    int64_t n = length < 0 ? size - offset : std::min<int64_t>(length, size - offset);
    std::string out(static_cast<size_t>(n), '\0');
    int64_t done = 0;
    while (done < n) {
      ssize_t r = ::pread(fd, out.data() + done, n - done, offset + done);
      if (r < 0 && errno == EINTR) continue;
      if (r <= 0) {
        ::close(fd);
        return Errno("read", path);
      }
      done += r;
    }
    ::close(fd);
    return out;
  }

  absl::StatusOr<int64_t> Size(const std::string& key) override {
    std::error_code ec;
    auto size = fs::file_size(Path(key), ec);
    if (ec) return absl::NotFoundError(absl::StrCat("no blob ", key));
    return static_cast<int64_t>(size);
  }

  absl::Status Delete(const std::string& key) override {
    if (!ValidKey(key)) return absl::InvalidArgumentError(absl::StrCat("bad blob key ", key));
    std::string path = Path(key);
    if (int e = Fault("unlink", path)) return ErrnoStatus(e, "unlink", path);
    struct stat st;
    const bool existed = ::stat(path.c_str(), &st) == 0;
    if (::unlink(path.c_str()) != 0) {
      if (errno == ENOENT) return absl::OkStatus();
      return Errno("unlink", path);
    }
    if (existed) AddUsed(-static_cast<int64_t>(st.st_size));
    return absl::OkStatus();
  }

  absl::StatusOr<std::vector<std::string>> List(const std::string& prefix) override {
    std::vector<std::string> keys;
    std::error_code ec;
    fs::path base = fs::path(root_) / prefix;
    if (!fs::exists(base, ec)) return keys;
    for (auto it = fs::recursive_directory_iterator(base, ec);
         !ec && it != fs::recursive_directory_iterator(); it.increment(ec)) {
      if (!it->is_regular_file()) continue;
      std::string rel = fs::relative(it->path(), root_).string();
      if (!absl::EndsWith(rel, kTempSuffix)) keys.push_back(rel);
    }
    return keys;
  }

  absl::StatusOr<int> DeleteAll(const std::string& prefix) override {
    if (!ValidKey(prefix)) return absl::InvalidArgumentError(absl::StrCat("bad blob folder ", prefix));
    ASSIGN_OR_RETURN(std::vector<std::string> keys, List(prefix));
    int removed = 0;
    for (const std::string& key : keys) {
      RETURN_IF_ERROR(Delete(key));
      ++removed;
    }
    // Empty folders, deepest first (fs::remove refuses a folder that is not empty, e.g. one a
    // write in progress still uses).
    std::error_code ec;
    const fs::path base = fs::path(root_) / prefix;
    std::vector<fs::path> dirs;
    for (auto it = fs::recursive_directory_iterator(base, ec); !ec && it != fs::recursive_directory_iterator();
         it.increment(ec)) {
      std::error_code type_ec;
      if (it->is_directory(type_ec)) dirs.push_back(it->path());
    }
    std::sort(dirs.begin(), dirs.end(),
              [](const fs::path& a, const fs::path& b) { return a.string().size() > b.string().size(); });
    for (const fs::path& dir : dirs) fs::remove(dir, ec);
    fs::remove(base, ec);
    return removed;
  }

  int RemoveTemporaries() override {
    int removed = 0;
    std::error_code ec;
    for (auto it = fs::recursive_directory_iterator(root_, ec);
         !ec && it != fs::recursive_directory_iterator(); it.increment(ec)) {
      if (it->is_regular_file() && absl::EndsWith(it->path().string(), kTempSuffix)) {
        std::error_code rm;
        if (fs::remove(it->path(), rm)) ++removed;
      }
    }
    return removed;
  }

  std::string LocalPath(const std::string& key) override { return ValidKey(key) ? Path(key) : ""; }

 private:
  std::string Path(const std::string& key) const { return root_ + "/" + key; }

  // The committed blobs' bytes at start (temporaries are not counted: recovery removes them).
  int64_t ScanUsedBytes() const {
    int64_t total = 0;
    std::error_code ec;
    for (auto it = fs::recursive_directory_iterator(root_, ec);
         !ec && it != fs::recursive_directory_iterator(); it.increment(ec)) {
      std::error_code size_ec;
      if (!it->is_regular_file(size_ec) || absl::EndsWith(it->path().string(), kTempSuffix)) continue;
      auto size = it->file_size(size_ec);
      if (!size_ec) total += static_cast<int64_t>(size);
    }
    return total;
  }

  std::string root_;
  BlobStoreOptions options_;
  uint64_t salt_ = 0;
  std::atomic<uint64_t> counter_{0};
  std::atomic<int64_t> used_{0};
};

absl::Status FileBlobWriter::Append(std::string_view bytes) {
  if (fd_ < 0) return absl::FailedPreconditionError("blob writer closed");
  // Refused before a byte is written when the limits say the disk is (nearly) full.
  RETURN_IF_ERROR(store_->CheckLimits(size_, static_cast<int64_t>(bytes.size())));
  RETURN_IF_ERROR(store_->WriteAll(fd_, bytes, temp_));
  size_ += static_cast<int64_t>(bytes.size());
  return absl::OkStatus();
}

absl::Status FileBlobWriter::Commit() {
  if (fd_ < 0) return absl::FailedPreconditionError("blob writer closed");
  if (int e = store_->Fault("fsync", temp_)) return ErrnoStatus(e, "fsync", temp_);
  if (::fsync(fd_) != 0) return Errno("fsync", temp_);
  ::close(fd_);
  fd_ = -1;
  // A blob replaced under the same key no longer counts (content-addressed frames: same size).
  struct stat old;
  const int64_t replaced = ::stat(final_.c_str(), &old) == 0 ? static_cast<int64_t>(old.st_size) : 0;
  if (::rename(temp_.c_str(), final_.c_str()) != 0) return Errno("rename", final_);
  committed_ = true;
  store_->AddUsed(size_ - replaced);
  return FsyncPath(fs::path(final_).parent_path().string(), O_RDONLY | O_DIRECTORY);
}

}  // namespace

absl::StatusOr<std::unique_ptr<BlobStore>> NewFileBlobStore(const std::string& root,
                                                            BlobStoreOptions options) {
  std::error_code ec;
  fs::create_directories(root, ec);
  if (ec) return absl::UnavailableError(absl::StrCat("mkdir ", root, ": ", ec.message()));
  std::string canonical = fs::canonical(root, ec).string();
  if (ec) return absl::UnavailableError(absl::StrCat("canonical ", root, ": ", ec.message()));
  return std::unique_ptr<BlobStore>(new FileBlobStore(canonical, std::move(options)));
}

}  // namespace rgbd::server

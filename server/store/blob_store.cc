#include "server/store/blob_store.h"

#include <fcntl.h>
#include <unistd.h>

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

absl::Status Errno(std::string_view what, const std::string& path) {
  int e = errno;
  std::string message = absl::StrCat(std::string(what), " ", path, ": ", std::strerror(e));
  if (e == ENOSPC || e == EDQUOT) return absl::ResourceExhaustedError(message);
  return absl::UnavailableError(message);
}

absl::Status FsyncPath(const std::string& path, int flags) {
  int fd = ::open(path.c_str(), flags | O_CLOEXEC);
  if (fd < 0) return Errno("open", path);
  int rc = ::fsync(fd);
  ::close(fd);
  if (rc != 0) return Errno("fsync", path);
  return absl::OkStatus();
}

absl::Status WriteAll(int fd, std::string_view bytes, const std::string& path) {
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

class FileBlobWriter : public BlobWriter {
 public:
  FileBlobWriter(int fd, std::string temp, std::string final_path)
      : fd_(fd), temp_(std::move(temp)), final_(std::move(final_path)) {}
  ~FileBlobWriter() override {
    if (fd_ >= 0) ::close(fd_);
    if (!committed_) ::unlink(temp_.c_str());
  }
  absl::Status Append(std::string_view bytes) override {
    if (fd_ < 0) return absl::FailedPreconditionError("blob writer closed");
    RETURN_IF_ERROR(WriteAll(fd_, bytes, temp_));
    size_ += static_cast<int64_t>(bytes.size());
    return absl::OkStatus();
  }
  int64_t size() const override { return size_; }
  absl::Status Commit() override {
    if (fd_ < 0) return absl::FailedPreconditionError("blob writer closed");
    if (::fsync(fd_) != 0) return Errno("fsync", temp_);
    ::close(fd_);
    fd_ = -1;
    if (::rename(temp_.c_str(), final_.c_str()) != 0) return Errno("rename", final_);
    committed_ = true;
    return FsyncPath(fs::path(final_).parent_path().string(), O_RDONLY | O_DIRECTORY);
  }

 private:
  int fd_;
  std::string temp_;
  std::string final_;
  int64_t size_ = 0;
  bool committed_ = false;
};

class FileBlobStore : public BlobStore {
 public:
  explicit FileBlobStore(std::string root) : root_(std::move(root)) {
    std::random_device rd;
    salt_ = (static_cast<uint64_t>(rd()) << 32) ^ rd();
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
      if (ec) {
        return absl::UnavailableError(absl::StrCat("mkdir ", dir, ": ", ec.message()));
      }
      // Make the new directory entries durable too.
      for (fs::path p = dir; p.string().size() > root_.size(); p = p.parent_path()) {
        (void)FsyncPath(p.parent_path().string(), O_RDONLY | O_DIRECTORY);
      }
    }
    std::string temp = absl::StrCat(final_path, ".", salt_, "-", counter_++, kTempSuffix);
    int fd = ::open(temp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (fd < 0) return Errno("create", temp);
    return std::unique_ptr<BlobWriter>(new FileBlobWriter(fd, temp, final_path));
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
    if (::unlink(path.c_str()) != 0 && errno != ENOENT) return Errno("unlink", path);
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

  std::string root_;
  uint64_t salt_ = 0;
  std::atomic<uint64_t> counter_{0};
};

}  // namespace

absl::StatusOr<std::unique_ptr<BlobStore>> NewFileBlobStore(const std::string& root) {
  std::error_code ec;
  fs::create_directories(root, ec);
  if (ec) return absl::UnavailableError(absl::StrCat("mkdir ", root, ": ", ec.message()));
  std::string canonical = fs::canonical(root, ec).string();
  if (ec) return absl::UnavailableError(absl::StrCat("canonical ", root, ": ", ec.message()));
  return std::unique_ptr<BlobStore>(new FileBlobStore(canonical));
}

}  // namespace rgbd::server

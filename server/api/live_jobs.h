// What the server keeps in memory for live sessions (issue 13, docs/live.md):
//
// - a change counter for stored frames and commits, so that a worker's FetchFrames(follow) call
//   sleeps on a condition variable until the next frame of a live session is durable instead of
//   re-reading SQLite on a timer (the latency from a frame's acknowledgement to the worker is the
//   time to read its blob);
// - the newest LiveProgress each live job's worker sent with its heartbeat (frames processed,
//   lag, preview sequence), which GetJob, WatchJob and GET /v1/jobs/{id} add to the job. It
//   describes a running lease only, so it is not stored: after a restart the next heartbeat
//   brings it back;
// - the live sessions whose job was already started, so the job is enqueued with the first
//   stored frame and not again with every frame.
//
// Thread safety: every method may be called concurrently.
#pragma once

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <map>
#include <mutex>
#include <optional>
#include <set>
#include <string>

#include "proto/rgbd/v1/rgbd.pb.h"

namespace rgbd::server {

class LiveJobs {
 public:
  // Wakes the followers (a live frame was stored, or a session was committed).
  void Changed() {
    {
      std::lock_guard lock(mutex_);
      ++version_;
    }
    changed_.notify_all();
  }
  uint64_t version() const {
    std::lock_guard lock(mutex_);
    return version_;
  }
  // Blocks until the counter differs from `seen` or `timeout` passes; returns the counter.
  uint64_t WaitForChange(uint64_t seen, std::chrono::milliseconds timeout) {
    std::unique_lock lock(mutex_);
    changed_.wait_for(lock, timeout, [&] { return version_ != seen; });
    return version_;
  }

  // True the first time it is called for `session_id` (in this process).
  bool MarkStarted(const std::string& session_id) {
    std::lock_guard lock(mutex_);
    if (started_.count(session_id)) return false;
    if (started_.size() >= kMaxEntries) started_.erase(started_.begin());
    started_.insert(session_id);
    return true;
  }

  void PutProgress(const std::string& job_id, const v1::LiveProgress& progress) {
    std::lock_guard lock(mutex_);
    auto [it, inserted] = progress_.insert_or_assign(job_id, progress);
    if (inserted) {
      order_.push_back(job_id);
      // Bounded: the oldest jobs' entries go first.
      while (order_.size() > kMaxEntries) {
        progress_.erase(order_.front());
        order_.pop_front();
      }
    }
  }
  // A new lease: the previous worker's progress no longer holds; the job shows an empty one until
  // its new worker's first heartbeat.
  void ForgetProgress(const std::string& job_id) {
    std::lock_guard lock(mutex_);
    auto it = progress_.find(job_id);
    if (it == progress_.end()) return;
    it->second.Clear();
    it->second.set_newest_frame_index(-1);
  }
  std::optional<v1::LiveProgress> Progress(const std::string& job_id) const {
    std::lock_guard lock(mutex_);
    auto it = progress_.find(job_id);
    if (it == progress_.end()) return std::nullopt;
    return it->second;
  }

 private:
  static constexpr size_t kMaxEntries = 4096;
  mutable std::mutex mutex_;
  std::condition_variable changed_;
  uint64_t version_ = 0;
  std::set<std::string> started_;
  std::map<std::string, v1::LiveProgress> progress_;
  std::deque<std::string> order_;
};

}  // namespace rgbd::server

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <random>
#include <shared_mutex>
#include <unordered_map>

#include <nlohmann/json.hpp>

#include "absl/strings/str_cat.h"
#include "common/util/status_macros.h"
#include "server/queue/job_queue.h"

namespace rgbd::server {

const char* JobStateName(JobState state) {
  switch (state) {
    case JobState::kQueued: return "queued";
    case JobState::kRunning: return "running";
    case JobState::kSucceeded: return "succeeded";
    case JobState::kFailed: return "failed";
    case JobState::kCanceled: return "canceled";
  }
  return "unknown";
}

bool IsTerminal(JobState state) {
  return state == JobState::kSucceeded || state == JobState::kFailed ||
         state == JobState::kCanceled;
}

bool QueueOptions::Check(std::string* why) const {
  if (lease_ms < 100) {
    *why = "lease_ms must be >= 100";
    return false;
  }
  if (max_attempts < 1) {
    *why = "max_attempts must be >= 1";
    return false;
  }
  return true;
}

namespace {

constexpr const char* kColumns =
    "id, session_id, owner, name, state, stage, stage_progress, progress, stages, error, attempts, "
    "lease_id, lease_owner, lease_expiry_ms, heartbeat_ms, cancel_requested, frames, report, "
    "created_ms, started_ms, finished_ms, updated_ms";

std::string StagesToJson(const std::vector<StageRecord>& stages) {
  nlohmann::json j = nlohmann::json::array();
  for (const auto& s : stages) {
    j.push_back({{"name", s.name}, {"fraction", s.fraction}, {"seconds", s.seconds}});
  }
  return j.dump();
}

std::vector<StageRecord> StagesFromJson(const std::string& text) {
  std::vector<StageRecord> out;
  auto j = nlohmann::json::parse(text, nullptr, false);
  if (!j.is_array()) return out;
  for (const auto& e : j) {
    if (!e.is_object()) continue;
    // Field by field with type checks: value() throws on a null (a NaN written as JSON).
    auto number = [&](const char* key) {
      auto it = e.find(key);
      return it != e.end() && it->is_number() ? it->get<double>() : 0.0;
    };
    StageRecord s;
    auto name = e.find("name");
    if (name != e.end() && name->is_string()) s.name = name->get<std::string>();
    s.fraction = number("fraction");
    s.seconds = number("seconds");
    out.push_back(std::move(s));
  }
  return out;
}

JobRecord ReadJob(const Statement& st) {
  JobRecord j;
  j.id = st.Text(0);
  j.session_id = st.Text(1);
  j.owner = st.Int(2);
  j.name = st.Text(3);
  j.state = static_cast<JobState>(st.Int(4));
  j.stage = st.Text(5);
  j.stage_progress = st.Double(6);
  j.progress = st.Double(7);
  j.stages = StagesFromJson(st.Text(8));
  j.error = st.Text(9);
  j.attempts = static_cast<int>(st.Int(10));
  j.lease_id = st.Text(11);
  j.lease_owner = st.Text(12);
  j.lease_expiry_ms = st.Int(13);
  j.heartbeat_ms = st.Int(14);
  j.cancel_requested = st.Int(15) != 0;
  j.frames = static_cast<int32_t>(st.Int(16));
  j.report_json = st.Text(17);
  j.created_ms = st.Int(18);
  j.started_ms = st.Int(19);
  j.finished_ms = st.Int(20);
  j.updated_ms = st.Int(21);
  return j;
}

// NaN -> 0 (a NaN bound to SQLite is NULL, which the NOT NULL columns refuse).
double Clamp01(double v) { return v >= 0.0 ? (v > 1.0 ? 1.0 : v) : 0.0; }

class SqliteJobQueue : public JobQueue {
 public:
  SqliteJobQueue(SqliteDb* db, const Clock* clock, const QueueOptions& options)
      : db_(*db), clock_(*clock), options_(options) {
    std::random_device rd;
    rng_.seed((static_cast<uint64_t>(rd()) << 32) ^ rd());
  }

  absl::StatusOr<JobRecord> Enqueue(const NewJob& job) override {
    {
      std::lock_guard lock(db_.mutex());
      Transaction txn(db_);
      RETURN_IF_ERROR(txn.begin_status());
      ASSIGN_OR_RETURN(auto existing, GetLocked(job.id));
      if (existing) return *existing;
      int64_t now = clock_.NowMs();
      Statement st(db_,
                   "INSERT INTO jobs(id, session_id, owner, name, state, frames, created_ms, "
                   "updated_ms) VALUES(?,?,?,?,?,?,?,?)");
      st.Bind(1, job.id).Bind(2, job.session_id).Bind(3, job.owner).Bind(4, job.name);
      st.Bind(5, static_cast<int>(JobState::kQueued)).Bind(6, job.frames).Bind(7, now);
      st.Bind(8, now);
      RETURN_IF_ERROR(st.Run());
      RETURN_IF_ERROR(txn.Commit());
      Forget(job.id);
    }
    Bump();
    ASSIGN_OR_RETURN(auto created, Get(job.id));
    if (!created) return absl::InternalError("job vanished after insert");
    return *created;
  }

  // Served from the status cache when it holds the job (status polls are most of the traffic and
  // must not queue behind the writers' fsyncs on the database mutex); else read and remembered.
  absl::StatusOr<std::optional<JobRecord>> Get(const std::string& id) override {
    if (!options_.status_cache) {
      std::lock_guard lock(db_.mutex());
      return GetLocked(id);
    }
    {
      std::shared_lock cached(cache_mutex_);
      auto it = cache_.find(id);
      if (it != cache_.end()) return std::optional<JobRecord>(it->second);
    }
    std::lock_guard lock(db_.mutex());
    ASSIGN_OR_RETURN(auto job, GetLocked(id));
    if (job) Remember(*job);
    return job;
  }

  absl::StatusOr<std::vector<JobRecord>> List(int64_t owner, std::optional<JobState> state,
                                              int limit) override {
    std::lock_guard lock(db_.mutex());
    Statement st(db_, absl::StrCat("SELECT ", kColumns,
                                   " FROM jobs WHERE (? < 0 OR owner = ?) AND (? = 0 OR state = ?) "
                                   "ORDER BY seq DESC LIMIT ?"));
    int s = state ? static_cast<int>(*state) : 0;
    st.Bind(1, owner).Bind(2, owner).Bind(3, s).Bind(4, s).Bind(5, limit);
    std::vector<JobRecord> out;
    while (true) {
      ASSIGN_OR_RETURN(bool row, st.Step());
      if (!row) break;
      out.push_back(ReadJob(st));
    }
    return out;
  }

  absl::StatusOr<std::optional<LeaseGrant>> TryLease(const std::string& worker_id) override {
    if (shutdown_) return std::optional<LeaseGrant>();
    RETURN_IF_ERROR(ExpireLeases().status());
    std::optional<LeaseGrant> grant;
    {
      std::lock_guard lock(db_.mutex());
      Transaction txn(db_);
      RETURN_IF_ERROR(txn.begin_status());
      Statement pick(db_, "SELECT id FROM jobs WHERE state = ? ORDER BY seq LIMIT 1");
      pick.Bind(1, static_cast<int>(JobState::kQueued));
      ASSIGN_OR_RETURN(bool row, pick.Step());
      if (!row) return grant;
      std::string id = pick.Text(0);
      int64_t now = clock_.NowMs();
      std::string lease_id = NewLeaseId();
      Statement st(db_,
                   "UPDATE jobs SET state = ?, attempts = attempts + 1, lease_id = ?, "
                   "lease_owner = ?, lease_expiry_ms = ?, heartbeat_ms = ?, "
                   "started_ms = CASE WHEN started_ms = 0 THEN ? ELSE started_ms END, "
                   "updated_ms = ? WHERE id = ? AND state = ?");
      st.Bind(1, static_cast<int>(JobState::kRunning)).Bind(2, lease_id).Bind(3, worker_id);
      st.Bind(4, now + options_.lease_ms).Bind(5, now).Bind(6, now).Bind(7, now).Bind(8, id);
      st.Bind(9, static_cast<int>(JobState::kQueued));
      RETURN_IF_ERROR(st.Run());
      if (sqlite3_changes(db_.handle()) != 1) return grant;
      ASSIGN_OR_RETURN(auto job, GetLocked(id));
      RETURN_IF_ERROR(txn.Commit());
      Forget(id);
      grant = LeaseGrant{*job, lease_id, options_.lease_ms};
    }
    Bump();
    return grant;
  }

  absl::StatusOr<std::optional<LeaseGrant>> Lease(const std::string& worker_id,
                                                  int64_t wait_ms) override {
    auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(wait_ms);
    while (true) {
      uint64_t seen = version();
      ASSIGN_OR_RETURN(auto grant, TryLease(worker_id));
      if (grant || shutdown_) return grant;
      auto now = std::chrono::steady_clock::now();
      if (now >= deadline) return grant;
      // Wake on any change (a new or re-queued job) or after at most one second, so expired
      // leases of silent workers are noticed.
      int64_t left =
          std::chrono::duration_cast<std::chrono::milliseconds>(deadline - now).count();
      WaitForChange(seen, std::min<int64_t>(left, 1000));
    }
  }

  absl::StatusOr<HeartbeatResult> Heartbeat(const std::string& id, const std::string& lease_id,
                                            const ProgressUpdate& update) override {
    RETURN_IF_ERROR(ExpireLeases().status());
    HeartbeatResult result;
    {
      std::lock_guard lock(db_.mutex());
      Transaction txn(db_);
      RETURN_IF_ERROR(txn.begin_status());
      ASSIGN_OR_RETURN(auto job, GetLocked(id));
      if (!job) return absl::NotFoundError(absl::StrCat("no job ", id));
      if (job->lease_id != lease_id) {
        result.lease_lost = true;
        return result;
      }
      if (job->state == JobState::kCanceled) {
        result.cancel = true;
        return result;
      }
      if (job->state != JobState::kRunning) {
        result.lease_lost = true;
        return result;
      }
      int64_t now = clock_.NowMs();
      double progress = std::max(job->progress, Clamp01(update.progress));
      std::string stages =
          update.stages.empty() ? StagesToJson(job->stages) : StagesToJson(update.stages);
      Statement st(db_,
                   "UPDATE jobs SET lease_expiry_ms = ?, heartbeat_ms = ?, stage = ?, "
                   "stage_progress = ?, progress = ?, stages = ?, updated_ms = ? WHERE id = ?");
      st.Bind(1, now + options_.lease_ms).Bind(2, now).Bind(3, update.stage);
      st.Bind(4, Clamp01(update.stage_progress)).Bind(5, progress).Bind(6, stages).Bind(7, now);
      st.Bind(8, id);
      RETURN_IF_ERROR(st.Run());
      RETURN_IF_ERROR(txn.Commit());
      Forget(id);
      result.lease_ms = options_.lease_ms;
    }
    Bump();
    return result;
  }

  absl::Status CheckLease(const std::string& id, const std::string& lease_id) override {
    RETURN_IF_ERROR(ExpireLeases().status());
    std::lock_guard lock(db_.mutex());
    ASSIGN_OR_RETURN(auto job, GetLocked(id));
    if (!job) return absl::NotFoundError(absl::StrCat("no job ", id));
    return CheckLeaseOf(*job, lease_id);
  }

  absl::StatusOr<JobRecord> Complete(const std::string& id, const std::string& lease_id,
                                     const std::string& report_json) override {
    RETURN_IF_ERROR(ExpireLeases().status());
    JobRecord out;
    {
      std::lock_guard lock(db_.mutex());
      Transaction txn(db_);
      RETURN_IF_ERROR(txn.begin_status());
      ASSIGN_OR_RETURN(auto job, GetLocked(id));
      if (!job) return absl::NotFoundError(absl::StrCat("no job ", id));
      RETURN_IF_ERROR(CheckLeaseOf(*job, lease_id));
      int64_t now = clock_.NowMs();
      // The stage says "done" rather than the worker's last one (its artifact upload), so that
      // `rgbd status` and `watch` end on what the job is.
      Statement st(db_,
                   "UPDATE jobs SET state = ?, stage = 'done', progress = 1, stage_progress = 1, "
                   "report = ?, lease_expiry_ms = 0, finished_ms = ?, updated_ms = ? WHERE id = ?");
      st.Bind(1, static_cast<int>(JobState::kSucceeded)).Bind(2, report_json).Bind(3, now);
      st.Bind(4, now).Bind(5, id);
      RETURN_IF_ERROR(st.Run());
      ASSIGN_OR_RETURN(auto done, GetLocked(id));
      RETURN_IF_ERROR(txn.Commit());
      Forget(id);
      out = *done;
    }
    Bump();
    return out;
  }

  absl::StatusOr<JobRecord> Fail(const std::string& id, const std::string& lease_id,
                                 const std::string& error, bool retryable) override {
    RETURN_IF_ERROR(ExpireLeases().status());
    JobRecord out;
    {
      std::lock_guard lock(db_.mutex());
      Transaction txn(db_);
      RETURN_IF_ERROR(txn.begin_status());
      ASSIGN_OR_RETURN(auto job, GetLocked(id));
      if (!job) return absl::NotFoundError(absl::StrCat("no job ", id));
      if (job->state == JobState::kCanceled && job->lease_id == lease_id) return *job;
      RETURN_IF_ERROR(CheckLeaseOf(*job, lease_id));
      int64_t now = clock_.NowMs();
      bool requeue = retryable && job->attempts < options_.max_attempts;
      Statement st(db_,
                   "UPDATE jobs SET state = ?, error = ?, lease_id = CASE WHEN ? THEN '' ELSE "
                   "lease_id END, lease_expiry_ms = 0, finished_ms = ?, updated_ms = ? "
                   "WHERE id = ?");
      st.Bind(1, static_cast<int>(requeue ? JobState::kQueued : JobState::kFailed));
      st.Bind(2, requeue ? absl::StrCat("attempt ", job->attempts, " failed: ", error)
                         : (retryable ? absl::StrCat(error, " (after ", job->attempts,
                                                     " attempts)")
                                      : error));
      st.Bind(3, requeue).Bind(4, requeue ? 0 : now).Bind(5, now).Bind(6, id);
      RETURN_IF_ERROR(st.Run());
      ASSIGN_OR_RETURN(auto done, GetLocked(id));
      RETURN_IF_ERROR(txn.Commit());
      Forget(id);
      out = *done;
    }
    Bump();
    return out;
  }

  absl::StatusOr<JobRecord> Cancel(const std::string& id) override {
    JobRecord out;
    {
      std::lock_guard lock(db_.mutex());
      Transaction txn(db_);
      RETURN_IF_ERROR(txn.begin_status());
      ASSIGN_OR_RETURN(auto job, GetLocked(id));
      if (!job) return absl::NotFoundError(absl::StrCat("no job ", id));
      if (IsTerminal(job->state)) return *job;
      int64_t now = clock_.NowMs();
      // The lease id stays so the holder learns of the cancel at its next heartbeat.
      Statement st(db_,
                   "UPDATE jobs SET state = ?, cancel_requested = 1, error = 'canceled', "
                   "lease_expiry_ms = 0, finished_ms = ?, updated_ms = ? WHERE id = ?");
      st.Bind(1, static_cast<int>(JobState::kCanceled)).Bind(2, now).Bind(3, now).Bind(4, id);
      RETURN_IF_ERROR(st.Run());
      ASSIGN_OR_RETURN(auto done, GetLocked(id));
      RETURN_IF_ERROR(txn.Commit());
      Forget(id);
      out = *done;
    }
    Bump();
    return out;
  }

  absl::Status SetFrames(const std::string& id, int32_t frames) override {
    {
      std::lock_guard lock(db_.mutex());
      Statement st(db_, "UPDATE jobs SET frames = ?, updated_ms = ? WHERE id = ?");
      st.Bind(1, frames).Bind(2, clock_.NowMs()).Bind(3, id);
      RETURN_IF_ERROR(st.Run());
      Forget(id);
    }
    Bump();
    return absl::OkStatus();
  }

  void ForgetJob(const std::string& id) override {
    {
      // Under the database mutex like every other invalidation, so no fill in progress puts the
      // removed record back.
      std::lock_guard lock(db_.mutex());
      Forget(id);
    }
    Bump();
  }

  absl::StatusOr<int> ExpireLeases() override {
    int changed = 0;
    {
      std::lock_guard lock(db_.mutex());
      int64_t now = clock_.NowMs();
      // Cheap check first: most calls find nothing overdue.
      Statement any(db_, "SELECT COUNT(*) FROM jobs WHERE state = ? AND lease_expiry_ms < ?");
      any.Bind(1, static_cast<int>(JobState::kRunning)).Bind(2, now);
      ASSIGN_OR_RETURN(bool row, any.Step());
      if (!row || any.Int(0) == 0) return 0;
      Transaction txn(db_);
      RETURN_IF_ERROR(txn.begin_status());
      Statement fail(db_,
                     "UPDATE jobs SET state = ?, error = 'lease expired after ' || attempts || "
                     "' attempt(s) (max_attempts ' || ? || '); last worker ' || lease_owner, "
                     "finished_ms = ?, updated_ms = ? "
                     "WHERE state = ? AND lease_expiry_ms < ? AND attempts >= ?");
      fail.Bind(1, static_cast<int>(JobState::kFailed)).Bind(2, options_.max_attempts);
      fail.Bind(3, now).Bind(4, now).Bind(5, static_cast<int>(JobState::kRunning)).Bind(6, now);
      fail.Bind(7, options_.max_attempts);
      RETURN_IF_ERROR(fail.Run());
      changed += sqlite3_changes(db_.handle());
      Statement requeue(db_,
                        "UPDATE jobs SET state = ?, error = 'lease of ' || lease_owner || "
                        "' expired', lease_id = '', lease_expiry_ms = 0, updated_ms = ? "
                        "WHERE state = ? AND lease_expiry_ms < ?");
      requeue.Bind(1, static_cast<int>(JobState::kQueued)).Bind(2, now);
      requeue.Bind(3, static_cast<int>(JobState::kRunning)).Bind(4, now);
      RETURN_IF_ERROR(requeue.Run());
      changed += sqlite3_changes(db_.handle());
      RETURN_IF_ERROR(txn.Commit());
      if (changed > 0) ForgetAll();
    }
    if (changed > 0) Bump();
    return changed;
  }

  uint64_t version() const override { return version_.load(); }

  uint64_t WaitForChange(uint64_t seen, int64_t timeout_ms) override {
    std::unique_lock lock(wait_mutex_);
    cv_.wait_for(lock, std::chrono::milliseconds(timeout_ms),
                 [&] { return version_.load() != seen || shutdown_.load(); });
    return version_.load();
  }

  void Shutdown() override {
    shutdown_ = true;
    std::lock_guard lock(wait_mutex_);
    cv_.notify_all();
  }

 private:
  void Bump() {
    {
      std::lock_guard lock(wait_mutex_);
      ++version_;
    }
    cv_.notify_all();
  }

  absl::Status CheckLeaseOf(const JobRecord& job, const std::string& lease_id) {
    if (job.state == JobState::kCanceled) {
      return absl::FailedPreconditionError(absl::StrCat("job ", job.id, " was canceled"));
    }
    if (job.state != JobState::kRunning || job.lease_id.empty() || job.lease_id != lease_id) {
      return absl::FailedPreconditionError(
          absl::StrCat("lease ", lease_id, " is not the live lease of job ", job.id, " (",
                       JobStateName(job.state), ")"));
    }
    return absl::OkStatus();
  }

  // The status cache. Fills and invalidations both happen under the database mutex (fills right
  // after their SELECT, invalidations right after their COMMIT), so a fill never reinstates a
  // record older than the last committed change. Bounded: cleared when it grows past kCacheMax.
  static constexpr size_t kCacheMax = 8192;
  void Remember(const JobRecord& job) {
    std::unique_lock lock(cache_mutex_);
    if (cache_.size() >= kCacheMax) cache_.clear();
    cache_[job.id] = job;
  }
  void Forget(const std::string& id) {
    std::unique_lock lock(cache_mutex_);
    cache_.erase(id);
  }
  void ForgetAll() {
    std::unique_lock lock(cache_mutex_);
    cache_.clear();
  }

  absl::StatusOr<std::optional<JobRecord>> GetLocked(const std::string& id) {
    Statement st(db_, absl::StrCat("SELECT ", kColumns, " FROM jobs WHERE id = ?"));
    st.Bind(1, id);
    ASSIGN_OR_RETURN(bool row, st.Step());
    if (!row) return std::optional<JobRecord>();
    return std::optional<JobRecord>(ReadJob(st));
  }

  std::string NewLeaseId() {
    std::lock_guard lock(rng_mutex_);
    return absl::StrCat("lease-", absl::Hex(rng_(), absl::kZeroPad16));
  }

  SqliteDb& db_;
  const Clock& clock_;
  QueueOptions options_;
  std::mutex rng_mutex_;
  std::mt19937_64 rng_;
  std::mutex wait_mutex_;
  std::condition_variable cv_;
  std::atomic<uint64_t> version_{0};
  std::atomic<bool> shutdown_{false};
  std::shared_mutex cache_mutex_;
  std::unordered_map<std::string, JobRecord> cache_;
};

}  // namespace

std::unique_ptr<JobQueue> NewSqliteJobQueue(SqliteDb* db, const Clock* clock,
                                            const QueueOptions& options) {
  return std::make_unique<SqliteJobQueue>(db, clock, options);
}

}  // namespace rgbd::server

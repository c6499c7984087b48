#include <algorithm>

#include "absl/strings/str_cat.h"
#include "common/util/status_macros.h"
#include "server/store/metadata_store.h"

namespace rgbd::server {

const char* RoleName(Role role) {
  switch (role) {
    case Role::kClient: return "client";
    case Role::kWorker: return "worker";
    case Role::kAdmin: return "admin";
  }
  return "client";
}

absl::StatusOr<Role> ParseRole(const std::string& name) {
  if (name == "client") return Role::kClient;
  if (name == "worker") return Role::kWorker;
  if (name == "admin") return Role::kAdmin;
  return absl::InvalidArgumentError(
      absl::StrCat("unknown role '", name, "' (client, worker or admin)"));
}

namespace {

constexpr const char* kSessionColumns =
    "id, owner, client_key, name, device, calibration, expected_frames, color_codec, depth_codec, "
    "color_width, color_height, depth_width, depth_height, pipeline_options, live, committed, "
    "job_id, created_ms";

SessionRecord ReadSession(const Statement& st) {
  SessionRecord s;
  s.id = st.Text(0);
  s.owner = st.Int(1);
  s.client_key = st.Text(2);
  s.name = st.Text(3);
  s.device = st.Text(4);
  s.calibration = st.Text(5);
  s.expected_frames = static_cast<int32_t>(st.Int(6));
  s.color_codec = static_cast<int>(st.Int(7));
  s.depth_codec = static_cast<int>(st.Int(8));
  s.color_width = static_cast<int>(st.Int(9));
  s.color_height = static_cast<int>(st.Int(10));
  s.depth_width = static_cast<int>(st.Int(11));
  s.depth_height = static_cast<int>(st.Int(12));
  s.pipeline_options_json = st.Text(13);
  s.live = st.Int(14) != 0;
  s.committed = st.Int(15) != 0;
  s.job_id = st.Text(16);
  s.created_ms = st.Int(17);
  return s;
}

constexpr const char* kFrameColumns =
    "session_id, idx, color_timestamp, depth_timestamp, color_xxh64, depth_xxh64, color_size, "
    "depth_size, blob, created_ms";

StoredFrame ReadFrame(const Statement& st) {
  StoredFrame f;
  f.session_id = st.Text(0);
  f.index = static_cast<int32_t>(st.Int(1));
  f.color_timestamp = st.Double(2);
  f.depth_timestamp = st.Double(3);
  f.color_xxh64 = st.U64(4);
  f.depth_xxh64 = st.U64(5);
  f.color_size = st.Int(6);
  f.depth_size = st.Int(7);
  f.blob = st.Text(8);
  f.created_ms = st.Int(9);
  return f;
}

ArtifactRecord ReadArtifact(const Statement& st) {
  ArtifactRecord a;
  a.job_id = st.Text(0);
  a.name = st.Text(1);
  a.size = st.Int(2);
  a.xxh64 = st.U64(3);
  a.content_type = st.Text(4);
  a.blob = st.Text(5);
  a.created_ms = st.Int(6);
  return a;
}

class SqliteMetadataStore : public MetadataStore {
 public:
  SqliteMetadataStore(SqliteDb* db, const Clock* clock) : db_(*db), clock_(*clock) {}

  absl::StatusOr<TokenRecord> CreateToken(const std::string& name, Role role,
                                          const std::string& hash) override {
    std::lock_guard lock(db_.mutex());
    TokenRecord t;
    t.name = name;
    t.role = role;
    t.created_ms = clock_.NowMs();
    Statement st(db_, "INSERT INTO tokens(name, role, hash, created_ms) VALUES(?,?,?,?)");
    st.Bind(1, name).Bind(2, RoleName(role)).Bind(3, hash).Bind(4, t.created_ms);
    RETURN_IF_ERROR(st.Run());
    t.id = sqlite3_last_insert_rowid(db_.handle());
    return t;
  }

  absl::StatusOr<std::optional<TokenRecord>> FindToken(const std::string& hash) override {
    std::lock_guard lock(db_.mutex());
    Statement st(db_, "SELECT id, name, role, created_ms, revoked FROM tokens WHERE hash = ?");
    st.Bind(1, hash);
    ASSIGN_OR_RETURN(bool row, st.Step());
    if (!row) return std::optional<TokenRecord>();
    TokenRecord t;
    t.id = st.Int(0);
    t.name = st.Text(1);
    ASSIGN_OR_RETURN(t.role, ParseRole(st.Text(2)));
    t.created_ms = st.Int(3);
    t.revoked = st.Int(4) != 0;
    return std::optional<TokenRecord>(t);
  }

  absl::StatusOr<int> RevokeTokens(const std::string& name) override {
    std::lock_guard lock(db_.mutex());
    Statement st(db_, "UPDATE tokens SET revoked = 1 WHERE name = ? AND revoked = 0");
    st.Bind(1, name);
    RETURN_IF_ERROR(st.Run());
    return sqlite3_changes(db_.handle());
  }

  absl::StatusOr<Created> CreateSession(const SessionRecord& session,
                                        int64_t max_sessions_of_owner) override {
    std::lock_guard lock(db_.mutex());
    Transaction txn(db_);
    RETURN_IF_ERROR(txn.begin_status());
    if (!session.client_key.empty()) {
      Statement find(db_, absl::StrCat("SELECT ", kSessionColumns,
                                       " FROM sessions WHERE owner = ? AND client_key = ?"));
      find.Bind(1, session.owner).Bind(2, session.client_key);
      ASSIGN_OR_RETURN(bool row, find.Step());
      if (row) return Created{ReadSession(find), false};
    }
    if (max_sessions_of_owner > 0) {
      Statement count(db_, "SELECT COUNT(*) FROM sessions WHERE owner = ?");
      count.Bind(1, session.owner);
      ASSIGN_OR_RETURN(bool row, count.Step());
      if (row && count.Int(0) >= max_sessions_of_owner) {
        return absl::ResourceExhaustedError(absl::StrCat(
            "the token has ", count.Int(0), " sessions: max_sessions_per_token ",
            max_sessions_of_owner));
      }
    }
    SessionRecord s = session;
    s.created_ms = clock_.NowMs();
    Statement st(db_, absl::StrCat("INSERT INTO sessions(", kSessionColumns,
                                   ") VALUES(?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)"));
    st.Bind(1, s.id).Bind(2, s.owner).Bind(3, s.client_key).Bind(4, s.name).Bind(5, s.device);
    st.BindBlob(6, s.calibration).Bind(7, s.expected_frames).Bind(8, s.color_codec);
    st.Bind(9, s.depth_codec).Bind(10, s.color_width).Bind(11, s.color_height);
    st.Bind(12, s.depth_width).Bind(13, s.depth_height).Bind(14, s.pipeline_options_json);
    st.Bind(15, s.live).Bind(16, false).Bind(17, "").Bind(18, s.created_ms);
    RETURN_IF_ERROR(st.Run());
    RETURN_IF_ERROR(txn.Commit());
    s.committed = false;
    s.job_id.clear();
    return Created{s, true};
  }

  absl::StatusOr<std::optional<SessionRecord>> GetSession(const std::string& id) override {
    std::lock_guard lock(db_.mutex());
    return GetSessionLocked(id);
  }

  absl::StatusOr<std::vector<SessionRecord>> ListSessions(int64_t owner, int limit) override {
    std::lock_guard lock(db_.mutex());
    Statement st(db_, absl::StrCat("SELECT ", kSessionColumns,
                                   " FROM sessions WHERE (? < 0 OR owner = ?) "
                                   "ORDER BY created_ms DESC, id LIMIT ?"));
    st.Bind(1, owner).Bind(2, owner).Bind(3, limit);
    std::vector<SessionRecord> out;
    while (true) {
      ASSIGN_OR_RETURN(bool row, st.Step());
      if (!row) break;
      out.push_back(ReadSession(st));
    }
    return out;
  }

  absl::StatusOr<OwnerUsage> UsageOf(int64_t owner) override {
    std::lock_guard lock(db_.mutex());
    Statement st(db_,
                 "SELECT (SELECT COUNT(*) FROM sessions WHERE owner = ?1), "
                 "(SELECT COALESCE(SUM(f.color_size + f.depth_size), 0) FROM sessions s "
                 "JOIN frames f ON f.session_id = s.id WHERE s.owner = ?1)");
    st.Bind(1, owner);
    ASSIGN_OR_RETURN(bool row, st.Step());
    OwnerUsage usage;
    if (row) {
      usage.sessions = st.Int(0);
      usage.bytes = st.Int(1);
    }
    return usage;
  }

  absl::StatusOr<SessionCounts> CountFrames(const std::string& session_id) override {
    std::lock_guard lock(db_.mutex());
    return CountFramesLocked(session_id);
  }

  absl::StatusOr<SessionCounts> CountFramesLocked(const std::string& session_id) {
    Statement st(db_,
                 "SELECT COUNT(*), COALESCE(SUM(color_size + depth_size), 0) FROM frames "
                 "WHERE session_id = ?");
    st.Bind(1, session_id);
    ASSIGN_OR_RETURN(bool row, st.Step());
    SessionCounts c;
    if (row) {
      c.frames = static_cast<int32_t>(st.Int(0));
      c.bytes = st.Int(1);
    }
    return c;
  }

  absl::StatusOr<std::string> CommitSession(const std::string& session_id,
                                            const std::string& job_id) override {
    std::lock_guard lock(db_.mutex());
    Transaction txn(db_);
    RETURN_IF_ERROR(txn.begin_status());
    ASSIGN_OR_RETURN(auto session, GetSessionLocked(session_id));
    if (!session) return absl::NotFoundError(absl::StrCat("no session ", session_id));
    if (session->committed) return session->job_id;
    std::string id = session->job_id.empty() ? job_id : session->job_id;
    Statement st(db_, "UPDATE sessions SET committed = 1, job_id = ? WHERE id = ?");
    st.Bind(1, id).Bind(2, session_id);
    RETURN_IF_ERROR(st.Run());
    RETURN_IF_ERROR(txn.Commit());
    return id;
  }

  absl::Status SetSessionJob(const std::string& session_id, const std::string& job_id) override {
    std::lock_guard lock(db_.mutex());
    Statement st(db_, "UPDATE sessions SET job_id = ? WHERE id = ? AND job_id = ''");
    st.Bind(1, job_id).Bind(2, session_id);
    return st.Run();
  }

  absl::StatusOr<InsertFrameResult> InsertFrame(const StoredFrame& frame) override {
    ASSIGN_OR_RETURN(auto results, InsertFrames({frame}));
    return results.front();
  }

  absl::StatusOr<std::vector<InsertFrameResult>> InsertFrames(
      const std::vector<StoredFrame>& frames) override {
    std::lock_guard lock(db_.mutex());
    Transaction txn(db_);
    RETURN_IF_ERROR(txn.begin_status());
    std::vector<InsertFrameResult> out;
    out.reserve(frames.size());
    for (const StoredFrame& frame : frames) {
      ASSIGN_OR_RETURN(InsertFrameResult r, InsertFrameLocked(frame));
      out.push_back(r);
    }
    RETURN_IF_ERROR(txn.Commit());
    return out;
  }

  // Inside the caller's transaction.
  absl::StatusOr<InsertFrameResult> InsertFrameLocked(const StoredFrame& frame) {
    ASSIGN_OR_RETURN(auto session, GetSessionLocked(frame.session_id));
    if (!session) return InsertFrameResult::kUnknownSession;
    if (session->committed) return InsertFrameResult::kCommitted;
    ASSIGN_OR_RETURN(auto existing, GetFrameLocked(frame.session_id, frame.index));
    if (existing) {
      bool same = existing->color_xxh64 == frame.color_xxh64 &&
                  existing->depth_xxh64 == frame.depth_xxh64 &&
                  existing->color_size == frame.color_size && existing->depth_size == frame.depth_size;
      return same ? InsertFrameResult::kDuplicate : InsertFrameResult::kConflict;
    }
    Statement st(db_, absl::StrCat("INSERT INTO frames(", kFrameColumns,
                                   ") VALUES(?,?,?,?,?,?,?,?,?,?)"));
    st.Bind(1, frame.session_id).Bind(2, frame.index).Bind(3, frame.color_timestamp);
    st.Bind(4, frame.depth_timestamp).Bind(5, frame.color_xxh64).Bind(6, frame.depth_xxh64);
    st.Bind(7, frame.color_size).Bind(8, frame.depth_size).Bind(9, frame.blob);
    st.Bind(10, clock_.NowMs());
    RETURN_IF_ERROR(st.Run());
    return InsertFrameResult::kStored;
  }

  absl::StatusOr<std::optional<StoredFrame>> GetFrame(const std::string& session_id,
                                                      int32_t index) override {
    std::lock_guard lock(db_.mutex());
    return GetFrameLocked(session_id, index);
  }

  absl::StatusOr<std::vector<StoredFrame>> ListFrames(const std::string& session_id,
                                                      int32_t begin, int32_t end) override {
    std::lock_guard lock(db_.mutex());
    Statement st(db_, absl::StrCat("SELECT ", kFrameColumns,
                                   " FROM frames WHERE session_id = ? AND idx >= ? AND idx < ? "
                                   "ORDER BY idx"));
    st.Bind(1, session_id).Bind(2, begin).Bind(3, end);
    std::vector<StoredFrame> out;
    while (true) {
      ASSIGN_OR_RETURN(bool row, st.Step());
      if (!row) break;
      out.push_back(ReadFrame(st));
    }
    return out;
  }

  absl::StatusOr<std::vector<std::string>> AllFrameBlobs() override {
    return Column("SELECT blob FROM frames");
  }

  absl::StatusOr<DeletedData> DeleteSessionData(const std::string& session_id, const std::string& job_id) override {
    std::lock_guard lock(db_.mutex());
    Transaction txn(db_);
    RETURN_IF_ERROR(txn.begin_status());
    DeletedData out;
    std::vector<std::string> jobs;
    bool found = false;
    if (!session_id.empty()) {
      ASSIGN_OR_RETURN(auto session, GetSessionLocked(session_id));
      if (session) {
        found = true;
        out.session_id = session->id;
        out.owner = session->owner;
        ASSIGN_OR_RETURN(SessionCounts counts, CountFramesLocked(session->id));
        out.frames = counts.frames;
        out.bytes = counts.bytes;
        // Frames first: their rows refer to the session (foreign key).
        RETURN_IF_ERROR(RunWithId("DELETE FROM frames WHERE session_id = ?", session->id));
        RETURN_IF_ERROR(RunWithId("DELETE FROM sessions WHERE id = ?", session->id));
        out.blob_prefixes.push_back(absl::StrCat("frames/", session->id, "/"));
        Statement of_session(db_, "SELECT id FROM jobs WHERE session_id = ?");
        of_session.Bind(1, session->id);
        while (true) {
          ASSIGN_OR_RETURN(bool row, of_session.Step());
          if (!row) break;
          jobs.push_back(of_session.Text(0));
        }
      }
    }
    if (!job_id.empty() && std::find(jobs.begin(), jobs.end(), job_id) == jobs.end()) {
      Statement job(db_, "SELECT owner FROM jobs WHERE id = ?");
      job.Bind(1, job_id);
      ASSIGN_OR_RETURN(bool row, job.Step());
      if (row) {
        if (!found) out.owner = job.Int(0);
        found = true;
        jobs.push_back(job_id);
      }
    }
    if (!found) {
      return absl::NotFoundError(absl::StrCat("no session ", session_id, " or job ", job_id));
    }
    for (const std::string& id : jobs) {
      Statement count(db_, "SELECT COUNT(*) FROM artifacts WHERE job_id = ?");
      count.Bind(1, id);
      ASSIGN_OR_RETURN(bool row, count.Step());
      if (row) out.artifacts += static_cast<int32_t>(count.Int(0));
      RETURN_IF_ERROR(RunWithId("DELETE FROM artifacts WHERE job_id = ?", id));
      RETURN_IF_ERROR(RunWithId("DELETE FROM jobs WHERE id = ?", id));
      out.blob_prefixes.push_back(absl::StrCat("artifacts/", id, "/"));
    }
    if (!jobs.empty()) {
      const bool named = std::find(jobs.begin(), jobs.end(), job_id) != jobs.end();
      out.job_id = named ? job_id : jobs.front();
    }
    RETURN_IF_ERROR(RecordPendingLocked(out.blob_prefixes));
    RETURN_IF_ERROR(txn.Commit());
    return out;
  }

  absl::StatusOr<DeletedData> DeleteFrameData(const std::string& session_id) override {
    std::lock_guard lock(db_.mutex());
    Transaction txn(db_);
    RETURN_IF_ERROR(txn.begin_status());
    ASSIGN_OR_RETURN(auto session, GetSessionLocked(session_id));
    if (!session) return absl::NotFoundError(absl::StrCat("no session ", session_id));
    // An uncommitted session may still be taking frames, which the folder's removal would race.
    if (!session->committed) {
      return absl::FailedPreconditionError(absl::StrCat("session ", session_id, " is not committed"));
    }
    DeletedData out;
    out.session_id = session->id;
    out.job_id = session->job_id;
    out.owner = session->owner;
    ASSIGN_OR_RETURN(SessionCounts counts, CountFramesLocked(session->id));
    out.frames = counts.frames;
    out.bytes = counts.bytes;
    RETURN_IF_ERROR(RunWithId("DELETE FROM frames WHERE session_id = ?", session->id));
    out.blob_prefixes.push_back(absl::StrCat("frames/", session->id, "/"));
    RETURN_IF_ERROR(RecordPendingLocked(out.blob_prefixes));
    RETURN_IF_ERROR(txn.Commit());
    return out;
  }

  absl::StatusOr<std::vector<std::string>> PendingDeletions() override {
    return Column("SELECT prefix FROM pending_deletions ORDER BY requested_ms, prefix");
  }

  absl::Status FinishDeletion(const std::string& prefix) override {
    std::lock_guard lock(db_.mutex());
    return RunWithId("DELETE FROM pending_deletions WHERE prefix = ?", prefix);
  }

  absl::StatusOr<std::vector<SessionRecord>> IdleUncommittedSessions(int64_t before_ms, int limit) override {
    std::lock_guard lock(db_.mutex());
    Statement st(db_, absl::StrCat("SELECT ", kSessionColumns,
                                   " FROM sessions s WHERE s.committed = 0 AND s.created_ms < ?1 "
                                   "AND COALESCE((SELECT MAX(f.created_ms) FROM frames f "
                                   "WHERE f.session_id = s.id), 0) < ?1 "
                                   "ORDER BY s.created_ms, s.id LIMIT ?2"));
    st.Bind(1, before_ms).Bind(2, limit);
    std::vector<SessionRecord> out;
    while (true) {
      ASSIGN_OR_RETURN(bool row, st.Step());
      if (!row) break;
      out.push_back(ReadSession(st));
    }
    return out;
  }

  absl::StatusOr<std::vector<std::string>> SessionsWithFramesOfJobsFinishedBefore(int64_t before_ms,
                                                                                  int limit) override {
    std::lock_guard lock(db_.mutex());
    // State values are rgbd.v1.JobState: 3 succeeded, 4 failed, 5 canceled.
    Statement st(db_,
                 "SELECT s.id FROM jobs j JOIN sessions s ON s.id = j.session_id "
                 "WHERE j.state IN (3, 4, 5) AND j.finished_ms > 0 AND j.finished_ms < ? "
                 "AND s.committed = 1 AND EXISTS (SELECT 1 FROM frames f WHERE f.session_id = s.id) "
                 "ORDER BY j.finished_ms, s.id LIMIT ?");
    st.Bind(1, before_ms).Bind(2, limit);
    std::vector<std::string> out;
    while (true) {
      ASSIGN_OR_RETURN(bool row, st.Step());
      if (!row) break;
      out.push_back(st.Text(0));
    }
    return out;
  }

  absl::StatusOr<std::optional<std::string>> PutArtifact(const ArtifactRecord& a) override {
    std::lock_guard lock(db_.mutex());
    Transaction txn(db_);
    RETURN_IF_ERROR(txn.begin_status());
    {
      // Checked in the transaction: a deletion that removed the job between the upload's lease
      // check and here must not leave an artifact row behind.
      Statement job(db_, "SELECT 1 FROM jobs WHERE id = ?");
      job.Bind(1, a.job_id);
      ASSIGN_OR_RETURN(bool row, job.Step());
      if (!row) {
        return absl::FailedPreconditionError(absl::StrCat("no job ", a.job_id, " (deleted)"));
      }
    }
    // A plain string and a flag, not std::optional<std::string>: GCC 12 reports a false
    // -Wmaybe-uninitialized on moving the optional out at -O3.
    std::string old_blob;
    bool had_old = false;
    {
      Statement find(db_, "SELECT blob FROM artifacts WHERE job_id = ? AND name = ?");
      find.Bind(1, a.job_id).Bind(2, a.name);
      ASSIGN_OR_RETURN(bool row, find.Step());
      if (row) {
        old_blob = find.Text(0);
        had_old = true;
      }
    }
    Statement st(db_,
                 "INSERT OR REPLACE INTO artifacts(job_id, name, size, xxh64, content_type, blob, "
                 "created_ms) VALUES(?,?,?,?,?,?,?)");
    st.Bind(1, a.job_id).Bind(2, a.name).Bind(3, a.size).Bind(4, a.xxh64).Bind(5, a.content_type);
    st.Bind(6, a.blob).Bind(7, clock_.NowMs());
    RETURN_IF_ERROR(st.Run());
    RETURN_IF_ERROR(txn.Commit());
    if (!had_old || old_blob == a.blob) return std::optional<std::string>();
    return std::optional<std::string>(std::move(old_blob));
  }

  absl::StatusOr<std::vector<ArtifactRecord>> ListArtifacts(const std::string& job_id) override {
    std::lock_guard lock(db_.mutex());
    Statement st(db_,
                 "SELECT job_id, name, size, xxh64, content_type, blob, created_ms FROM artifacts "
                 "WHERE job_id = ? ORDER BY name");
    st.Bind(1, job_id);
    std::vector<ArtifactRecord> out;
    while (true) {
      ASSIGN_OR_RETURN(bool row, st.Step());
      if (!row) break;
      out.push_back(ReadArtifact(st));
    }
    return out;
  }

  absl::StatusOr<std::optional<ArtifactRecord>> GetArtifact(const std::string& job_id,
                                                            const std::string& name) override {
    std::lock_guard lock(db_.mutex());
    Statement st(db_,
                 "SELECT job_id, name, size, xxh64, content_type, blob, created_ms FROM artifacts "
                 "WHERE job_id = ? AND name = ?");
    st.Bind(1, job_id).Bind(2, name);
    ASSIGN_OR_RETURN(bool row, st.Step());
    if (!row) return std::optional<ArtifactRecord>();
    return std::optional<ArtifactRecord>(ReadArtifact(st));
  }

  absl::StatusOr<std::vector<std::string>> AllArtifactBlobs() override {
    return Column("SELECT blob FROM artifacts");
  }

 private:
  // Runs a statement with one text parameter. Caller holds the db mutex.
  absl::Status RunWithId(const char* sql, const std::string& id) {
    Statement st(db_, sql);
    st.Bind(1, id);
    return st.Run();
  }

  absl::Status RecordPendingLocked(const std::vector<std::string>& prefixes) {
    const int64_t now = clock_.NowMs();
    for (const std::string& prefix : prefixes) {
      Statement st(db_, "INSERT OR REPLACE INTO pending_deletions(prefix, requested_ms) VALUES(?, ?)");
      st.Bind(1, prefix).Bind(2, now);
      RETURN_IF_ERROR(st.Run());
    }
    return absl::OkStatus();
  }

  absl::StatusOr<std::optional<SessionRecord>> GetSessionLocked(const std::string& id) {
    Statement st(db_, absl::StrCat("SELECT ", kSessionColumns, " FROM sessions WHERE id = ?"));
    st.Bind(1, id);
    ASSIGN_OR_RETURN(bool row, st.Step());
    if (!row) return std::optional<SessionRecord>();
    return std::optional<SessionRecord>(ReadSession(st));
  }

  absl::StatusOr<std::optional<StoredFrame>> GetFrameLocked(const std::string& session_id,
                                                            int32_t index) {
    Statement st(db_, absl::StrCat("SELECT ", kFrameColumns,
                                   " FROM frames WHERE session_id = ? AND idx = ?"));
    st.Bind(1, session_id).Bind(2, index);
    ASSIGN_OR_RETURN(bool row, st.Step());
    if (!row) return std::optional<StoredFrame>();
    return std::optional<StoredFrame>(ReadFrame(st));
  }

  absl::StatusOr<std::vector<std::string>> Column(const char* sql) {
    std::lock_guard lock(db_.mutex());
    Statement st(db_, sql);
    std::vector<std::string> out;
    while (true) {
      ASSIGN_OR_RETURN(bool row, st.Step());
      if (!row) break;
      out.push_back(st.Text(0));
    }
    return out;
  }

  SqliteDb& db_;
  const Clock& clock_;
};

}  // namespace

std::unique_ptr<MetadataStore> NewSqliteMetadataStore(SqliteDb* db, const Clock* clock) {
  return std::make_unique<SqliteMetadataStore>(db, clock);
}

}  // namespace rgbd::server

#include "server/store/sqlite_db.h"

#include "absl/strings/str_cat.h"
#include "common/util/status_macros.h"

namespace rgbd::server {
namespace {

// The status of a failed SQLite call. A full or unwritable disk is not an internal error: the
// caller (an upload) reports it as RESOURCE_EXHAUSTED / UNAVAILABLE naming the database file, and
// a retry succeeds once space returns (docs/operations.md, "Disk full").
absl::Status SqliteStatus(int rc, std::string_view what, const char* message) {
  std::string text = absl::StrCat("sqlite ", std::string(what), ": ", message);
  switch (rc & 0xff) {
    case SQLITE_FULL:
      return absl::ResourceExhaustedError(absl::StrCat("database disk full: ", text));
    case SQLITE_READONLY:
    case SQLITE_IOERR:
    case SQLITE_CANTOPEN:
    case SQLITE_BUSY:
    case SQLITE_LOCKED:
      return absl::UnavailableError(absl::StrCat("database unavailable: ", text));
    default:
      return absl::InternalError(text);
  }
}

absl::Status SqliteError(sqlite3* db, std::string_view what) {
  return SqliteStatus(sqlite3_extended_errcode(db), what, sqlite3_errmsg(db));
}

}  // namespace

absl::StatusOr<std::unique_ptr<SqliteDb>> SqliteDb::Open(const std::string& path,
                                                         int busy_timeout_ms) {
  sqlite3* raw = nullptr;
  int rc = sqlite3_open_v2(path.c_str(), &raw,
                           SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_FULLMUTEX,
                           nullptr);
  if (rc != SQLITE_OK) {
    std::string message = raw ? sqlite3_errmsg(raw) : "out of memory";
    sqlite3_close(raw);
    return absl::UnavailableError(absl::StrCat("cannot open database ", path, ": ", message));
  }
  std::unique_ptr<SqliteDb> db(new SqliteDb(raw));
  sqlite3_busy_timeout(raw, busy_timeout_ms);
  RETURN_IF_ERROR(db->Exec("PRAGMA journal_mode=WAL; PRAGMA synchronous=FULL; "
                           "PRAGMA foreign_keys=ON;"));
  return db;
}

SqliteDb::~SqliteDb() { sqlite3_close_v2(db_); }

absl::Status SqliteDb::Exec(const std::string& sql) {
  char* err = nullptr;
  if (int rc = sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, &err); rc != SQLITE_OK) {
    std::string message = err ? err : sqlite3_errmsg(db_);
    sqlite3_free(err);
    return SqliteStatus(rc, "exec", message.c_str());
  }
  return absl::OkStatus();
}

int SqliteDb::SchemaVersion() {
  Statement st(*this, "PRAGMA user_version");
  auto row = st.Step();
  return row.ok() && *row ? static_cast<int>(st.Int(0)) : -1;
}

absl::Status SqliteDb::Migrate(const std::vector<std::string>& migrations) {
  std::lock_guard lock(mutex_);
  int version = SchemaVersion();
  if (version < 0) return SqliteError(db_, "user_version");
  if (version > static_cast<int>(migrations.size())) {
    return absl::FailedPreconditionError(
        absl::StrCat("database schema version ", version, " is newer than this server (",
                     migrations.size(), ")"));
  }
  for (size_t i = version; i < migrations.size(); ++i) {
    Transaction txn(*this);
    RETURN_IF_ERROR(txn.begin_status());
    RETURN_IF_ERROR(Exec(migrations[i]));
    RETURN_IF_ERROR(Exec(absl::StrCat("PRAGMA user_version=", i + 1)));
    RETURN_IF_ERROR(txn.Commit());
  }
  return absl::OkStatus();
}

Statement::Statement(SqliteDb& db, std::string_view sql) : db_(db) {
  if (sqlite3_prepare_v2(db.handle(), sql.data(), static_cast<int>(sql.size()), &stmt_,
                         nullptr) != SQLITE_OK) {
    status_ = SqliteError(db.handle(), absl::StrCat("prepare `", std::string(sql), "`"));
  }
}

Statement::~Statement() { sqlite3_finalize(stmt_); }

Statement& Statement::Bind(int i, int64_t v) {
  if (stmt_) sqlite3_bind_int64(stmt_, i, v);
  return *this;
}
Statement& Statement::Bind(int i, double v) {
  if (stmt_) sqlite3_bind_double(stmt_, i, v);
  return *this;
}
Statement& Statement::Bind(int i, std::string_view v) {
  if (stmt_) sqlite3_bind_text(stmt_, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT);
  return *this;
}
Statement& Statement::BindBlob(int i, std::string_view v) {
  if (stmt_) sqlite3_bind_blob(stmt_, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT);
  return *this;
}

absl::StatusOr<bool> Statement::Step() {
  RETURN_IF_ERROR(status_);
  int rc = sqlite3_step(stmt_);
  if (rc == SQLITE_ROW) return true;
  if (rc == SQLITE_DONE) return false;
  if (rc == SQLITE_CONSTRAINT) {
    return absl::AlreadyExistsError(absl::StrCat("sqlite: ", sqlite3_errmsg(db_.handle())));
  }
  return SqliteError(db_.handle(), "step");
}

absl::Status Statement::Run() {
  while (true) {
    ASSIGN_OR_RETURN(bool row, Step());
    if (!row) return absl::OkStatus();
  }
}

absl::Status Statement::Reset() {
  RETURN_IF_ERROR(status_);
  sqlite3_reset(stmt_);
  sqlite3_clear_bindings(stmt_);
  return absl::OkStatus();
}

int64_t Statement::Int(int col) const { return sqlite3_column_int64(stmt_, col); }
double Statement::Double(int col) const { return sqlite3_column_double(stmt_, col); }
std::string Statement::Text(int col) const {
  const void* p = sqlite3_column_blob(stmt_, col);
  int n = sqlite3_column_bytes(stmt_, col);
  return p ? std::string(static_cast<const char*>(p), n) : std::string();
}
bool Statement::IsNull(int col) const { return sqlite3_column_type(stmt_, col) == SQLITE_NULL; }

Transaction::Transaction(SqliteDb& db) : db_(db) { status_ = db_.Exec("BEGIN IMMEDIATE"); }

Transaction::~Transaction() {
  if (status_.ok() && !done_) (void)db_.Exec("ROLLBACK");
}

absl::Status Transaction::Commit() {
  RETURN_IF_ERROR(status_);
  absl::Status s = db_.Exec("COMMIT");
  if (s.ok()) done_ = true;
  return s;
}

}  // namespace rgbd::server

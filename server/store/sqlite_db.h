// A small RAII layer over one SQLite connection: open with WAL + busy timeout, numbered schema
// migrations, prepared statements and IMMEDIATE transactions.
//
// Thread safety: a SqliteDb is one connection; callers serialize on mutex() for every statement
// and transaction (the metadata store and the job queue share one SqliteDb and one mutex, so each
// of their operations is atomic with respect to the other).
#pragma once

#include <sqlite3.h>

#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace rgbd::server {

class SqliteDb {
 public:
  // Opens (creating) the database at `path` in WAL mode, synchronous=FULL (a committed
  // transaction survives power loss), foreign keys on, and the given busy timeout.
  static absl::StatusOr<std::unique_ptr<SqliteDb>> Open(const std::string& path,
                                                        int busy_timeout_ms = 5000);
  ~SqliteDb();
  SqliteDb(const SqliteDb&) = delete;
  SqliteDb& operator=(const SqliteDb&) = delete;

  // Applies migrations[i] for every i >= PRAGMA user_version, each in its own transaction that
  // also sets user_version = i + 1. Fails when the database is newer than the list.
  absl::Status Migrate(const std::vector<std::string>& migrations);
  // Runs one or more statements without results. Caller holds mutex().
  absl::Status Exec(const std::string& sql);
  int SchemaVersion();

  sqlite3* handle() { return db_; }
  std::mutex& mutex() { return mutex_; }

 private:
  explicit SqliteDb(sqlite3* db) : db_(db) {}
  sqlite3* db_;
  std::mutex mutex_;
};

// A prepared statement. Bind indices start at 1, column indices at 0.
class Statement {
 public:
  Statement(SqliteDb& db, std::string_view sql);
  ~Statement();
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;

  const absl::Status& prepare_status() const { return status_; }
  Statement& Bind(int i, int64_t v);
  Statement& Bind(int i, int v) { return Bind(i, static_cast<int64_t>(v)); }
  Statement& Bind(int i, uint64_t v) { return Bind(i, static_cast<int64_t>(v)); }
  Statement& Bind(int i, bool v) { return Bind(i, static_cast<int64_t>(v ? 1 : 0)); }
  Statement& Bind(int i, double v);
  Statement& Bind(int i, std::string_view v);
  Statement& Bind(int i, const std::string& v) { return Bind(i, std::string_view(v)); }
  Statement& Bind(int i, const char* v) { return Bind(i, std::string_view(v)); }
  Statement& BindBlob(int i, std::string_view v);

  // Steps once: true when a row is available, false when done.
  absl::StatusOr<bool> Step();
  // Steps to completion ignoring rows.
  absl::Status Run();
  absl::Status Reset();

  int64_t Int(int col) const;
  uint64_t U64(int col) const { return static_cast<uint64_t>(Int(col)); }
  double Double(int col) const;
  std::string Text(int col) const;
  bool IsNull(int col) const;

 private:
  SqliteDb& db_;
  sqlite3_stmt* stmt_ = nullptr;
  absl::Status status_;
};

// BEGIN IMMEDIATE on construction; ROLLBACK on destruction unless Commit() succeeded.
// Caller holds the db mutex for the transaction's lifetime.
class Transaction {
 public:
  explicit Transaction(SqliteDb& db);
  ~Transaction();
  const absl::Status& begin_status() const { return status_; }
  absl::Status Commit();

 private:
  SqliteDb& db_;
  absl::Status status_;
  bool done_ = false;
};

}  // namespace rgbd::server

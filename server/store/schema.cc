#include "server/store/schema.h"

namespace rgbd::server {

const std::vector<std::string>& ServerMigrations() {
  static const std::vector<std::string> kMigrations = {
      // 1: tokens, sessions, frames, jobs, artifacts.
      R"sql(
CREATE TABLE tokens(
  id INTEGER PRIMARY KEY,
  name TEXT NOT NULL,
  role TEXT NOT NULL,
  hash TEXT NOT NULL UNIQUE,          -- hex SHA-256 of the token; the token itself is never stored
  created_ms INTEGER NOT NULL,
  revoked INTEGER NOT NULL DEFAULT 0);
CREATE TABLE sessions(
  id TEXT PRIMARY KEY,
  owner INTEGER NOT NULL,             -- tokens.id
  client_key TEXT NOT NULL DEFAULT '',
  name TEXT NOT NULL DEFAULT '',
  device TEXT NOT NULL DEFAULT '',
  calibration BLOB,                   -- serialized rgbd.v1.SensorCalibration
  expected_frames INTEGER NOT NULL,
  color_codec INTEGER NOT NULL,
  depth_codec INTEGER NOT NULL,
  color_width INTEGER NOT NULL, color_height INTEGER NOT NULL,
  depth_width INTEGER NOT NULL, depth_height INTEGER NOT NULL,
  pipeline_options TEXT NOT NULL DEFAULT '',
  live INTEGER NOT NULL DEFAULT 0,
  committed INTEGER NOT NULL DEFAULT 0,
  job_id TEXT NOT NULL DEFAULT '',
  created_ms INTEGER NOT NULL);
CREATE UNIQUE INDEX sessions_by_client_key ON sessions(owner, client_key) WHERE client_key <> '';
CREATE TABLE frames(
  session_id TEXT NOT NULL REFERENCES sessions(id),
  idx INTEGER NOT NULL,
  color_timestamp REAL NOT NULL, depth_timestamp REAL NOT NULL,
  color_xxh64 INTEGER NOT NULL, depth_xxh64 INTEGER NOT NULL,
  color_size INTEGER NOT NULL, depth_size INTEGER NOT NULL,
  blob TEXT NOT NULL,                 -- blob key: colour bytes then depth bytes
  created_ms INTEGER NOT NULL,
  PRIMARY KEY(session_id, idx)) WITHOUT ROWID;
CREATE TABLE jobs(
  seq INTEGER PRIMARY KEY AUTOINCREMENT,  -- queue order
  id TEXT NOT NULL UNIQUE,
  session_id TEXT NOT NULL,
  owner INTEGER NOT NULL,
  name TEXT NOT NULL DEFAULT '',
  state INTEGER NOT NULL,             -- rgbd.v1.JobState values
  stage TEXT NOT NULL DEFAULT '',
  stage_progress REAL NOT NULL DEFAULT 0,
  progress REAL NOT NULL DEFAULT 0,
  stages TEXT NOT NULL DEFAULT '[]',  -- JSON [{"name","fraction","seconds"}]
  error TEXT NOT NULL DEFAULT '',
  attempts INTEGER NOT NULL DEFAULT 0,
  lease_id TEXT NOT NULL DEFAULT '',
  lease_owner TEXT NOT NULL DEFAULT '',
  lease_expiry_ms INTEGER NOT NULL DEFAULT 0,
  heartbeat_ms INTEGER NOT NULL DEFAULT 0,
  cancel_requested INTEGER NOT NULL DEFAULT 0,
  frames INTEGER NOT NULL DEFAULT 0,
  report TEXT NOT NULL DEFAULT '',
  created_ms INTEGER NOT NULL,
  started_ms INTEGER NOT NULL DEFAULT 0,
  finished_ms INTEGER NOT NULL DEFAULT 0,
  updated_ms INTEGER NOT NULL);
CREATE INDEX jobs_by_state ON jobs(state, seq);
CREATE INDEX jobs_by_owner ON jobs(owner, seq);
CREATE TABLE artifacts(
  job_id TEXT NOT NULL,
  name TEXT NOT NULL,
  size INTEGER NOT NULL,
  xxh64 INTEGER NOT NULL,
  content_type TEXT NOT NULL,
  blob TEXT NOT NULL,
  created_ms INTEGER NOT NULL,
  PRIMARY KEY(job_id, name)) WITHOUT ROWID;
)sql",
      // 2: deletions (DeleteSession/DeleteJob, expiry, retention). A deletion removes its rows in
      // one transaction that also records the blob folders to empty here; the folders are emptied
      // after the commit and the record dropped, so a crash in between leaves a record that the
      // next start (or the periodic sweep) finishes, never a row without its blob.
      R"sql(
CREATE TABLE pending_deletions(
  prefix TEXT PRIMARY KEY,            -- a blob folder: "frames/<session>/" or "artifacts/<job>/"
  requested_ms INTEGER NOT NULL) WITHOUT ROWID;
CREATE INDEX jobs_by_session ON jobs(session_id);
)sql",
  };
  return kMigrations;
}

}  // namespace rgbd::server

// rgbd-server as a library: options (flags and --config JSON), the wiring of store, queue, auth,
// gRPC services, HTTP gateway and local workers, start, drain and stop. main.cc only parses
// flags and calls RunServer / RunTokenCreate.
#pragma once

#include <atomic>
#include <memory>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "server/api/call_policy.h"
#include "server/api/http_gateway.h"
#include "server/api/ingest.h"
#include "server/api/lifecycle.h"
#include "server/queue/job_queue.h"
#include "server/store/blob_store.h"

namespace rgbd::server {

struct ServerOptions {
  std::string data_dir;                      // required: SQLite database and blobs live here
  std::string listen = "127.0.0.1:50051";    // gRPC host:port (port 0 picks one)
  std::string http = "127.0.0.1:8080";       // HTTP gateway host:port (port 0 picks one; "" = off)
  int workers = 1;                           // local rgbd-worker processes to spawn
  std::string tls_cert;                      // PEM files; both or neither
  std::string tls_key;
  std::string worker_binary;                 // default: rgbd-worker next to this executable
  QueueOptions queue;                        // lease_ms, max_attempts
  IngestLimits ingest;                       // max_payload_bytes, max_frames_per_session
  int64_t max_artifact_bytes = int64_t{4} << 30;
  int drain_seconds = 10;                    // how long SIGTERM waits for running calls
  int token_cache_ms = 1000;                 // a valid token's lookup is reused this long (0 = off);
                                             // a revocation takes effect within it
  CallLimits calls;                          // server-side deadlines (call_policy.h)
  BlobStoreOptions blob_store;               // max_data_bytes, min_free_bytes (and a test hook)
  LifecycleOptions lifecycle;                // session expiry, frame retention, sweep period
  // Time of the records, leases and sweeps; null: the system clock. Tests pass a FakeClock to
  // move time forward (expiry, retention). Not owned; must outlive the server.
  const Clock* clock = nullptr;
  HttpGatewayOptions http_gateway;           // the gateway's timeouts, connection caps, Range cap
  bool Check(std::string* why) const;
};

// Reads a JSON config file: {"lease_ms", "max_attempts", "max_payload_bytes",
// "max_frames_per_session", "max_artifact_bytes", "drain_seconds", "workers", "worker_binary",
// "token_cache_ms", "max_sessions_per_token", "max_bytes_per_token", "max_streams_per_token",
// "idle_stream_timeout_ms", "max_unary_call_ms", "max_stream_call_ms", "max_data_bytes",
// "min_free_bytes", "session_expiry_ms", "frame_retention_ms", "sweep_interval_ms", and the HTTP
// gateway's "http_header_timeout_ms", "http_keep_alive_timeout_ms", "http_body_timeout_ms",
// "http_send_timeout_ms", "http_max_requests_per_connection", "http_max_connections",
// "http_max_connections_per_address", "http_threads", "http_max_ranges"};
// unknown keys are an error (typos should not pass silently).
absl::Status LoadConfigFile(const std::string& path, ServerOptions* options);

// A running server. Thread-safe Shutdown().
class ServerApp {
 public:
  static absl::StatusOr<std::unique_ptr<ServerApp>> Start(const ServerOptions& options);
  ~ServerApp();
  int grpc_port() const;
  int http_port() const;
  // Drains (no new leases or frames, running calls get drain_seconds) and stops everything.
  void Shutdown();
  // Blocks until Shutdown() finished.
  void Wait();

  struct Impl;

 private:
  explicit ServerApp(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// `rgbd-server --data DIR ...`: starts, prints "listening grpc=HOST:PORT http=HOST:PORT", waits
// for SIGTERM/SIGINT, drains, returns the exit code.
int RunServer(const ServerOptions& options);
// `rgbd-server token create --data DIR --name NAME --role ROLE`: prints the token.
int RunTokenCreate(const std::string& data_dir, const std::string& name, const std::string& role);
// `rgbd-server token revoke --data DIR --name NAME`: revokes every token of that name (a running
// server stops accepting them within its token_cache_ms); prints how many. Exit 1 when none.
int RunTokenRevoke(const std::string& data_dir, const std::string& name);

}  // namespace rgbd::server

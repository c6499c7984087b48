#include "server/api/server_app.h"

#include <signal.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <mutex>
#include <set>

#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/grpcpp.h>
#include <grpcpp/health_check_service_interface.h>
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "common/util/status_macros.h"
#include "server/api/http_gateway.h"
#include "server/api/services.h"
#include "server/api/worker_pool.h"
#include "server/auth/auth.h"
#include "server/store/blob_store.h"
#include "server/store/metadata_store.h"
#include "server/store/schema.h"

namespace rgbd::server {
namespace {

namespace fs = std::filesystem;

struct HostPort {
  std::string host;
  int port = 0;
};

absl::StatusOr<HostPort> ParseHostPort(const std::string& text) {
  auto colon = text.rfind(':');
  if (colon == std::string::npos) return absl::InvalidArgumentError(absl::StrCat("not HOST:PORT: ", text));
  HostPort hp;
  hp.host = text.substr(0, colon);
  if (!absl::SimpleAtoi(text.substr(colon + 1), &hp.port) || hp.port < 0 || hp.port > 65535) {
    return absl::InvalidArgumentError(absl::StrCat("bad port in ", text));
  }
  if (hp.host.empty()) hp.host = "0.0.0.0";
  return hp;
}

absl::StatusOr<std::string> ReadFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat("cannot read ", path));
  return std::string(std::istreambuf_iterator<char>(in), {});
}

std::string DefaultWorkerBinary() {
  std::error_code ec;
  fs::path self = fs::read_symlink("/proc/self/exe", ec);
  if (ec) return "rgbd-worker";
  return (self.parent_path() / "rgbd-worker").string();
}

}  // namespace

bool ServerOptions::Check(std::string* why) const {
  if (data_dir.empty()) {
    *why = "--data DIR is required";
    return false;
  }
  if (workers < 0) {
    *why = "--workers must be >= 0";
    return false;
  }
  if (tls_cert.empty() != tls_key.empty()) {
    *why = "--tls-cert and --tls-key go together";
    return false;
  }
  if (drain_seconds < 0 || token_cache_ms < 0) {
    *why = "drain_seconds and token_cache_ms must be >= 0";
    return false;
  }
  if (blob_store.max_data_bytes < 0 || blob_store.min_free_bytes < 0) {
    *why = "max_data_bytes and min_free_bytes must be >= 0 (0 = none)";
    return false;
  }
  return queue.Check(why) && ingest.Check(why) && calls.Check(why) && lifecycle.Check(why) &&
         http_gateway.Check(why);
}

absl::Status LoadConfigFile(const std::string& path, ServerOptions* options) {
  ASSIGN_OR_RETURN(std::string text, ReadFile(path));
  auto j = nlohmann::json::parse(text, nullptr, false);
  if (!j.is_object()) return absl::InvalidArgumentError(absl::StrCat(path, ": not a JSON object"));
  http::HttpLimits& http = options->http_gateway.limits;
  try {
    for (auto& [key, value] : j.items()) {
      if (key == "lease_ms") options->queue.lease_ms = value.get<int64_t>();
      else if (key == "max_attempts") options->queue.max_attempts = value.get<int>();
      else if (key == "max_payload_bytes") options->ingest.max_payload_bytes = value.get<int64_t>();
      else if (key == "max_frames_per_session") options->ingest.max_frames_per_session = value.get<int32_t>();
      else if (key == "max_artifact_bytes") options->max_artifact_bytes = value.get<int64_t>();
      else if (key == "drain_seconds") options->drain_seconds = value.get<int>();
      else if (key == "workers") options->workers = value.get<int>();
      else if (key == "worker_binary") options->worker_binary = value.get<std::string>();
      else if (key == "token_cache_ms") options->token_cache_ms = value.get<int>();
      else if (key == "max_sessions_per_token") options->ingest.max_sessions_per_token = value.get<int64_t>();
      else if (key == "max_bytes_per_token") options->ingest.max_bytes_per_token = value.get<int64_t>();
      else if (key == "max_streams_per_token") options->ingest.max_streams_per_token = value.get<int32_t>();
      else if (key == "idle_stream_timeout_ms") options->ingest.idle_stream_timeout_ms = value.get<int64_t>();
      else if (key == "max_unary_call_ms") options->calls.max_unary_call_ms = value.get<int64_t>();
      else if (key == "max_stream_call_ms") options->calls.max_stream_call_ms = value.get<int64_t>();
      else if (key == "max_data_bytes") options->blob_store.max_data_bytes = value.get<int64_t>();
      else if (key == "min_free_bytes") options->blob_store.min_free_bytes = value.get<int64_t>();
      else if (key == "session_expiry_ms") options->lifecycle.session_expiry_ms = value.get<int64_t>();
      else if (key == "frame_retention_ms") options->lifecycle.frame_retention_ms = value.get<int64_t>();
      else if (key == "sweep_interval_ms") options->lifecycle.sweep_interval_ms = value.get<int64_t>();
      else if (key == "http_header_timeout_ms") http.header_timeout_ms = value.get<int64_t>();
      else if (key == "http_keep_alive_timeout_ms") http.keep_alive_timeout_ms = value.get<int64_t>();
      else if (key == "http_body_timeout_ms") http.body_timeout_ms = value.get<int64_t>();
      else if (key == "http_send_timeout_ms") http.send_timeout_ms = value.get<int64_t>();
      else if (key == "http_max_requests_per_connection") http.max_requests_per_connection = value.get<int>();
      else if (key == "http_max_connections") http.max_connections = value.get<int>();
      else if (key == "http_max_connections_per_address") http.max_connections_per_address = value.get<int>();
      else if (key == "http_threads") http.threads = value.get<int>();
      else if (key == "http_max_ranges") options->http_gateway.ranges.max_ranges = value.get<int>();
      else return absl::InvalidArgumentError(absl::StrCat(path, ": unknown key '", key, "'"));
    }
  } catch (const nlohmann::json::exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": ", e.what()));
  }
  return absl::OkStatus();
}

struct ServerApp::Impl {
  ServerOptions options;
  SystemClock system_clock;
  const Clock* clock = &system_clock;  // options.clock when given
  std::unique_ptr<SqliteDb> db;
  std::unique_ptr<MetadataStore> store;
  std::unique_ptr<BlobStore> blobs;
  std::unique_ptr<JobQueue> queue;
  std::unique_ptr<Authenticator> auth;
  std::unique_ptr<FrameIngestor> ingestor;
  std::atomic<bool> draining{false};
  std::unique_ptr<CaptureService> capture;
  std::unique_ptr<JobsService> jobs;
  std::unique_ptr<WorkerService> worker;
  std::unique_ptr<CallPolicy> call_policy;  // before grpc_server: it outlives the server
  std::unique_ptr<grpc::Server> grpc_server;
  std::unique_ptr<HttpGateway> http;
  std::unique_ptr<WorkerPool> pool;
  std::unique_ptr<LifecycleSweeper> sweeper;
  HostPort grpc_address;
  int grpc_port = 0;
  int http_port = 0;
  std::mutex shutdown_mutex;
  std::condition_variable shutdown_cv;
  bool shut_down = false;

  absl::Status Recover(const ServiceDeps& deps);
};

// Startup repair after a crash: deletions whose rows went but whose blobs may not all have are
// finished, temporaries and unreferenced blobs go, committed sessions whose job was not yet
// created get it.
absl::Status ServerApp::Impl::Recover(const ServiceDeps& deps) {
  ASSIGN_OR_RETURN(int deletions, FinishPendingDeletions(deps));
  int temps = blobs->RemoveTemporaries();
  int orphans = 0;
  for (const char* prefix : {"frames/", "artifacts/"}) {
    ASSIGN_OR_RETURN(auto keys, blobs->List(prefix));
    ASSIGN_OR_RETURN(auto used, std::string(prefix) == "frames/" ? store->AllFrameBlobs()
                                                                 : store->AllArtifactBlobs());
    std::set<std::string> referenced(used.begin(), used.end());
    for (const auto& key : keys) {
      if (!referenced.count(key)) {
        RETURN_IF_ERROR(blobs->Delete(key));
        ++orphans;
      }
    }
  }
  ASSIGN_OR_RETURN(auto sessions, store->ListSessions(-1, 1 << 30));
  int repaired = 0;
  for (const auto& s : sessions) {
    if (!s.committed || s.job_id.empty()) continue;
    ASSIGN_OR_RETURN(auto job, queue->Get(s.job_id));
    if (job) continue;
    ASSIGN_OR_RETURN(auto counts, store->CountFrames(s.id));
    RETURN_IF_ERROR(queue->Enqueue({s.job_id, s.id, s.owner, s.name, counts.frames}).status());
    ++repaired;
  }
  if (deletions || temps || orphans || repaired) {
    spdlog::info(
        "recovery: finished {} deletions, removed {} temporary and {} unreferenced blobs, "
        "created {} jobs",
        deletions, temps, orphans, repaired);
  }
  return absl::OkStatus();
}

ServerApp::ServerApp(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}

ServerApp::~ServerApp() { Shutdown(); }

int ServerApp::grpc_port() const { return impl_->grpc_port; }
int ServerApp::http_port() const { return impl_->http_port; }

absl::StatusOr<std::unique_ptr<ServerApp>> ServerApp::Start(const ServerOptions& options) {
  std::string why;
  if (!options.Check(&why)) return absl::InvalidArgumentError(why);
  auto impl = std::make_unique<Impl>();
  Impl& s = *impl;
  s.options = options;
  std::error_code ec;
  fs::create_directories(options.data_dir, ec);
  if (ec) return absl::UnavailableError(absl::StrCat("cannot create ", options.data_dir, ": ", ec.message()));
  if (options.clock != nullptr) s.clock = options.clock;
  ASSIGN_OR_RETURN(s.db, SqliteDb::Open((fs::path(options.data_dir) / "rgbd.db").string()));
  RETURN_IF_ERROR(s.db->Migrate(ServerMigrations()));
  s.store = NewSqliteMetadataStore(s.db.get(), s.clock);
  ASSIGN_OR_RETURN(s.blobs, NewFileBlobStore((fs::path(options.data_dir) / "blobs").string(),
                                             options.blob_store));
  s.queue = NewSqliteJobQueue(s.db.get(), s.clock, options.queue);
  s.auth = std::make_unique<Authenticator>(s.store.get(), std::chrono::milliseconds(options.token_cache_ms));
  s.ingestor = std::make_unique<FrameIngestor>(s.store.get(), s.blobs.get(), s.queue.get(), options.ingest);

  ServiceDeps deps;
  deps.store = s.store.get();
  deps.blobs = s.blobs.get();
  deps.queue = s.queue.get();
  deps.auth = s.auth.get();
  deps.ingestor = s.ingestor.get();
  deps.draining = &s.draining;
  deps.max_artifact_bytes = options.max_artifact_bytes;
  if (options.calls.max_unary_call_ms > 0) {
    // A LeaseJob wait ends well before the server's deadline cuts the call, so a job is never
    // leased to a call that is already gone.
    deps.max_lease_wait_ms = static_cast<int32_t>(
        std::min<int64_t>(deps.max_lease_wait_ms, options.calls.max_unary_call_ms / 2));
  }
  RETURN_IF_ERROR(s.Recover(deps));
  s.capture = std::make_unique<CaptureService>(deps);
  s.jobs = std::make_unique<JobsService>(deps);
  s.worker = std::make_unique<WorkerService>(deps);

  ASSIGN_OR_RETURN(s.grpc_address, ParseHostPort(options.listen));
  std::shared_ptr<grpc::ServerCredentials> creds = grpc::InsecureServerCredentials();
  if (!options.tls_cert.empty()) {
    ASSIGN_OR_RETURN(std::string cert, ReadFile(options.tls_cert));
    ASSIGN_OR_RETURN(std::string key, ReadFile(options.tls_key));
    grpc::SslServerCredentialsOptions ssl;
    ssl.pem_key_cert_pairs.push_back({key, cert});
    creds = grpc::SslServerCredentials(ssl);
  }
  // grpc.health.v1.Health (SERVING until the drain starts) and server reflection, both from
  // grpc++ itself; they go through the same interceptor (deadlines, error counts).
  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  s.call_policy = std::make_unique<CallPolicy>(options.calls);
  grpc::ServerBuilder builder;
  std::vector<std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface>> interceptors;
  interceptors.push_back(s.call_policy->NewFactory());
  builder.experimental().SetInterceptorCreators(std::move(interceptors));
  builder.AddListeningPort(options.listen, creds, &s.grpc_port);
  // Room for two payloads at the limit plus the frame's other fields: bigger messages are cut
  // by gRPC (RESOURCE_EXHAUSTED) before they are buffered.
  int64_t max_message = 2 * options.ingest.max_payload_bytes + (1 << 20);
  builder.SetMaxReceiveMessageSize(static_cast<int>(std::min<int64_t>(max_message, INT32_MAX)));
  builder.SetMaxSendMessageSize(static_cast<int>(std::min<int64_t>(max_message, INT32_MAX)));
  builder.RegisterService(s.capture.get());
  builder.RegisterService(s.jobs.get());
  builder.RegisterService(s.worker.get());
  s.grpc_server = builder.BuildAndStart();
  if (!s.grpc_server || s.grpc_port == 0) {
    return absl::UnavailableError(absl::StrCat("cannot listen on ", options.listen));
  }
  // Health per service name too (a Kubernetes gRPC probe may name one); all follow the drain.
  if (auto* health = s.grpc_server->GetHealthCheckService()) {
    for (const char* service : {"rgbd.v1.Capture", "rgbd.v1.Jobs", "rgbd.v1.Worker"}) {
      health->SetServingStatus(service, true);
    }
  }
  if (!options.http.empty()) {
    ASSIGN_OR_RETURN(HostPort http, ParseHostPort(options.http));
    s.http = std::make_unique<HttpGateway>(deps, options.http_gateway);
    ASSIGN_OR_RETURN(s.http_port, s.http->Start(http.host, http.port, options.tls_cert, options.tls_key));
  }
  s.sweeper = std::make_unique<LifecycleSweeper>(deps, options.lifecycle, s.clock);
  if (options.workers > 0) {
    std::string binary = options.worker_binary.empty() ? DefaultWorkerBinary() : options.worker_binary;
    (void)s.store->RevokeTokens("local-workers");
    ASSIGN_OR_RETURN(std::string token, s.auth->CreateToken("local-workers", Role::kWorker));
    std::string host = s.grpc_address.host == "0.0.0.0" || s.grpc_address.host == "[::]"
                           ? "127.0.0.1"
                           : s.grpc_address.host;
    s.pool = std::make_unique<WorkerPool>(binary, absl::StrCat(host, ":", s.grpc_port), token,
                                          options.workers);
  }
  return std::unique_ptr<ServerApp>(new ServerApp(std::move(impl)));
}

void ServerApp::Shutdown() {
  Impl& s = *impl_;
  {
    std::lock_guard lock(s.shutdown_mutex);
    if (s.shut_down) return;
    s.shut_down = true;
  }
  spdlog::info("draining: no new leases or frames");
  s.draining = true;
  // Health checks answer NOT_SERVING from now on (load balancers stop sending new calls).
  if (auto* health = s.grpc_server->GetHealthCheckService()) health->SetServingStatus(false);
  s.queue->Shutdown();
  if (s.pool) s.pool->Stop();
  s.grpc_server->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(s.options.drain_seconds));
  s.grpc_server->Wait();
  if (s.http) s.http->Stop();
  s.sweeper.reset();  // a sweep in progress finishes its current step first
  spdlog::info("stopped");
  s.shutdown_cv.notify_all();
}

void ServerApp::Wait() {
  std::unique_lock lock(impl_->shutdown_mutex);
  impl_->shutdown_cv.wait(lock, [&] { return impl_->shut_down; });
}

int RunServer(const ServerOptions& options) {
  // Signals are taken by sigwait below; every thread started from here inherits the mask.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGTERM);
  sigaddset(&signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);
  ::signal(SIGPIPE, SIG_IGN);
  auto app = ServerApp::Start(options);
  if (!app.ok()) {
    spdlog::error("{}", app.status().ToString());
    std::cerr << "rgbd-server: " << app.status().message() << std::endl;
    return 1;
  }
  auto grpc_host = ParseHostPort(options.listen)->host;
  std::string http_part = "off";
  if (!options.http.empty()) {
    http_part = absl::StrCat(ParseHostPort(options.http)->host, ":", (*app)->http_port());
  }
  std::printf("listening grpc=%s:%d http=%s\n", grpc_host.c_str(), (*app)->grpc_port(),
              http_part.c_str());
  std::fflush(stdout);
  spdlog::info("serving gRPC on {}:{} and HTTP on {} with data in {}", grpc_host,
               (*app)->grpc_port(), http_part, options.data_dir);
  int sig = 0;
  sigwait(&signals, &sig);
  spdlog::info("signal {}: shutting down", sig);
  (*app)->Shutdown();
  return 0;
}

int RunTokenCreate(const std::string& data_dir, const std::string& name, const std::string& role) {
  auto parsed = ParseRole(role);
  if (!parsed.ok()) {
    std::cerr << "rgbd-server: " << parsed.status().message() << std::endl;
    return 2;
  }
  std::error_code ec;
  fs::create_directories(data_dir, ec);
  auto db = SqliteDb::Open((fs::path(data_dir) / "rgbd.db").string());
  if (!db.ok()) {
    std::cerr << "rgbd-server: " << db.status().message() << std::endl;
    return 1;
  }
  absl::Status migrated = (*db)->Migrate(ServerMigrations());
  if (!migrated.ok()) {
    std::cerr << "rgbd-server: " << migrated.message() << std::endl;
    return 1;
  }
  SystemClock clock;
  auto store = NewSqliteMetadataStore(db->get(), &clock);
  Authenticator auth(store.get());
  auto token = auth.CreateToken(name, *parsed);
  if (!token.ok()) {
    std::cerr << "rgbd-server: " << token.status().message() << std::endl;
    return 1;
  }
  std::cout << *token << std::endl;
  return 0;
}

int RunTokenRevoke(const std::string& data_dir, const std::string& name) {
  auto db = SqliteDb::Open((fs::path(data_dir) / "rgbd.db").string());
  if (!db.ok()) {
    std::cerr << "rgbd-server: " << db.status().message() << std::endl;
    return 1;
  }
  absl::Status migrated = (*db)->Migrate(ServerMigrations());
  if (!migrated.ok()) {
    std::cerr << "rgbd-server: " << migrated.message() << std::endl;
    return 1;
  }
  SystemClock clock;
  auto store = NewSqliteMetadataStore(db->get(), &clock);
  auto revoked = store->RevokeTokens(name);
  if (!revoked.ok()) {
    std::cerr << "rgbd-server: " << revoked.status().message() << std::endl;
    return 1;
  }
  std::cout << *revoked << std::endl;
  if (*revoked == 0) {
    std::cerr << "rgbd-server: no live token named '" << name << "'" << std::endl;
    return 1;
  }
  return 0;
}

}  // namespace rgbd::server

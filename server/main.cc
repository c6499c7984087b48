// rgbd-server: the capture + job server (docs/api.md). See CONTRACT.md for the flags.
//   rgbd-server --data DIR [--listen 127.0.0.1:50051] [--http 127.0.0.1:8080] [--workers N]
//               [--tls-cert FILE --tls-key FILE] [--config FILE]
//   rgbd-server token create --data DIR --name NAME [--role client|worker|admin]
//   rgbd-server token revoke --data DIR --name NAME
#include <iostream>

#include <CLI/CLI.hpp>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include "server/api/metrics.h"
#include "server/api/server_app.h"

int main(int argc, char** argv) {
  spdlog::set_default_logger(spdlog::stderr_color_mt("rgbd-server"));
  CLI::App app{"rgbd-server: RGB-D capture sessions, job queue, artifacts"};
  rgbd::server::ServerOptions options;
  std::string config;
  app.add_option("--data", options.data_dir, "data directory (SQLite database and blobs)");
  app.add_option("--listen", options.listen, "gRPC HOST:PORT (port 0 picks a free one)")
      ->capture_default_str();
  app.add_option("--http", options.http, "HTTP gateway HOST:PORT (port 0 picks; empty = off)")
      ->capture_default_str();
  auto* workers = app.add_option("--workers", options.workers, "local rgbd-worker processes")
                      ->capture_default_str();
  app.add_option("--tls-cert", options.tls_cert, "PEM certificate for gRPC and HTTP");
  app.add_option("--tls-key", options.tls_key, "PEM private key");
  app.add_option("--config", config, "JSON config (lease_ms, max_attempts, limits)");
  app.add_option("--lease-ms", options.queue.lease_ms, "job lease without heartbeat, ms")
      ->capture_default_str();
  app.add_option("--max-attempts", options.queue.max_attempts, "leases a job may use before it fails")
      ->capture_default_str();
  app.add_option("--worker-binary", options.worker_binary, "worker program (default: next to this one)");

  auto* token = app.add_subcommand("token", "manage API tokens");
  auto* create = token->add_subcommand("create", "create a token and print it");
  std::string token_data, token_name, token_role = "client";
  create->add_option("--data", token_data, "data directory")->required();
  create->add_option("--name", token_name, "token name")->required();
  create->add_option("--role", token_role, "client, worker or admin")
      ->check(CLI::IsMember({"client", "worker", "admin"}))
      ->capture_default_str();
  auto* revoke = token->add_subcommand("revoke", "revoke every token of a name");
  std::string revoke_data, revoke_name;
  revoke->add_option("--data", revoke_data, "data directory")->required();
  revoke->add_option("--name", revoke_name, "token name")->required();
  token->require_subcommand(1);

  CLI11_PARSE(app, argc, argv);
  if (create->parsed()) return rgbd::server::RunTokenCreate(token_data, token_name, token_role);
  if (revoke->parsed()) return rgbd::server::RunTokenRevoke(revoke_data, revoke_name);
  if (!config.empty()) {
    int flag_workers = options.workers;
    absl::Status loaded = rgbd::server::LoadConfigFile(config, &options);
    if (!loaded.ok()) {
      std::cerr << "rgbd-server: " << loaded.message() << std::endl;
      return 2;
    }
    if (workers->count() > 0) options.workers = flag_workers;  // the flag wins over the file
  }
  std::string why;
  if (!options.Check(&why)) {
    std::cerr << "rgbd-server: " << why << std::endl;
    return 2;
  }
  rgbd::server::GlobalServerCounters().workers = options.workers;  // GET /metrics rgbd_workers
  return rgbd::server::RunServer(options);
}

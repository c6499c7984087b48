// The HTTP gateway (cpp-httplib), the same Bearer tokens and ownership rules as gRPC:
//   GET /healthz                              200 "ok" (no token needed)
//   GET /v1/jobs[?state=running&limit=N]      {"jobs": [job, ...]}
//   GET /v1/jobs/{id}                         job JSON (convert.h JobJson)
//   GET /v1/jobs/{id}/artifacts               {"artifacts": [{name, size, xxh64, content_type}]}
//   GET /v1/jobs/{id}/artifacts/{name}        the bytes; Range (206/416), ETag = "xxh64 hex",
//                                             If-None-Match (304), Content-Type by extension
//   GET /readyz                               200 "ready" / 503 draining or queue down (no token)
//   GET /metrics                              Prometheus text format (metrics.h; no token)
//   GET /viewer/{id}, /viewer/assets/...      the browser viewer (viewer.h; the page's script
//                                             sends the token); /v1/jobs/{id}/viewer -> 302
// Missing or bad token: 401; another client's job: 404; worker token: 403.
#pragma once

#include <memory>
#include <string>
#include <thread>

#include "absl/status/statusor.h"
#include "server/api/services.h"

namespace httplib {
class Server;
}

namespace rgbd::server {

class HttpGateway {
 public:
  explicit HttpGateway(ServiceDeps deps);
  ~HttpGateway();
  // Binds host:port (port 0 picks one), optionally with TLS, and serves on a thread.
  // Returns the bound port.
  absl::StatusOr<int> Start(const std::string& host, int port, const std::string& tls_cert = "",
                            const std::string& tls_key = "");
  void Stop();

 private:
  void Routes();
  ServiceDeps deps_;
  std::unique_ptr<httplib::Server> server_;
  std::thread thread_;
  int listen_socket_ = -1;  // the listening socket, set by the socket-options hook at bind
};

}  // namespace rgbd::server

// The HTTP gateway (server/http: Boost.Beast, our route table and Range code), the same Bearer
// tokens and ownership rules as gRPC:
//   GET /healthz                              200 "ok" (no token needed)
//   GET /v1/jobs[?state=running&limit=N]      {"jobs": [job, ...]}
//   GET /v1/jobs/{id}                         job JSON (convert.h JobJson)
//   GET /v1/jobs/{id}/artifacts               {"artifacts": [{name, size, xxh64, content_type}]}
//   GET /v1/jobs/{id}/artifacts/{name}        the bytes; Range (206 / multipart 206 / 416, or 200
//                                             when ignored: http/byte_ranges.h), If-Range,
//                                             ETag = "xxh64 hex", If-None-Match (304),
//                                             Content-Type by extension
//   GET /readyz                               200 "ready" / 503 draining or queue down (no token)
//   GET /metrics                              Prometheus text format (metrics.h; no token)
//   GET /viewer/{id}, /viewer/assets/...      the browser viewer (viewer.h; the page's script
//                                             sends the token); /v1/jobs/{id}/viewer -> 302
// HEAD works wherever GET does. Missing or bad token: 401; another client's job: 404; worker
// token: 403; no such route: 404, another method on a known route: 405, both JSON
// {"error", "code"}. Routes match the raw path (a percent-encoded '/' stays "%2f"). The
// connection limits and timeouts are http::HttpLimits (docs/operations.md, "HTTP limits").
#pragma once

#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include "server/api/services.h"
#include "server/http/byte_ranges.h"
#include "server/http/http_server.h"

namespace rgbd::server {

struct HttpGatewayOptions {
  http::HttpLimits limits;        // timeouts and connection caps of the server
  http::ByteRangeOptions ranges;  // Range: at most max_ranges separate ranges, else 200 full
  bool Check(std::string* why) const { return limits.Check(why) && ranges.Check(why); }
};

class HttpGateway {
 public:
  explicit HttpGateway(ServiceDeps deps, HttpGatewayOptions options = {});
  ~HttpGateway();
  // Binds host:port (port 0 picks one), optionally with TLS, and serves on its threads.
  // Returns the bound port.
  absl::StatusOr<int> Start(const std::string& host, int port, const std::string& tls_cert = "",
                            const std::string& tls_key = "");
  void Stop();
  http::HttpServerStats stats() const;

 private:
  void Routes();
  ServiceDeps deps_;
  HttpGatewayOptions options_;
  http::HttpRouter router_;
  std::unique_ptr<http::HttpServer> server_;
};

}  // namespace rgbd::server

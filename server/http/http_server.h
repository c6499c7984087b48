// A small HTTP/1.1 server for the gateway (Boost.Beast + Asio, optionally TLS) and its route
// table. It replaced cpp-httplib 0.11.4, which serves one connection per pool thread with only
// per-recv timeouts, so 140 connections trickling a header line every 3 s held all 128 threads
// and /healthz timed out (docs/operations.md, "HTTP limits", has the evidence from httplib.h).
// Here every connection is asynchronous: a slow client holds a socket and a timer, not a
// thread, and each phase of a request has a deadline of its own:
//   - accept -> end of the request line and headers: header_timeout_ms (a total, not per recv;
//     TLS handshake included), then the connection is closed;
//   - the body: body_timeout_ms; over max_body_bytes -> 413; headers over max_header_bytes -> 431;
//   - each response chunk (at most 1 MiB) must be taken within send_timeout_ms;
//   - between keep-alive requests: keep_alive_timeout_ms for the next request's headers, and
//     at most max_requests_per_connection requests on one connection;
//   - at most max_connections open, max_connections_per_address from one client address; a
//     connection past a cap gets 503 / 429 (plain HTTP) or is closed (TLS) at once.
// Handlers run on the server's threads (`threads`); they may block (SQLite, blob reads) without
// stopping the other connections as long as fewer than `threads` block at once.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <regex>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace rgbd::server::http {

struct HttpLimits {
  int64_t header_timeout_ms = 5000;       // from accept to the end of the first request's headers
  int64_t keep_alive_timeout_ms = 5000;   // from a response's end to the end of the next headers
  int64_t body_timeout_ms = 10000;        // to receive a request body once its headers are in
  int64_t send_timeout_ms = 30000;        // for the client to take each response chunk (<= 1 MiB)
  int max_requests_per_connection = 100;  // then the response says Connection: close
  int max_connections = 1024;             // open connections in all; the next gets 503
  int max_connections_per_address = 64;   // open connections of one client IP; the next gets 429
  int64_t max_header_bytes = 16 * 1024;   // request line + headers; more -> 431
  int64_t max_body_bytes = 64 * 1024;     // request body (no route takes one); more -> 413
  int threads = 8;                        // threads running the connections and the handlers
  bool Check(std::string* why) const;
};

// A request as received. `path` is the raw path of the request-target (no query), never
// percent-decoded: routes match it as sent, so `%2f` in an id is not a '/'.
struct HttpRequest {
  std::string method;
  std::string target;  // the raw request-target
  std::string path;
  std::vector<std::pair<std::string, std::string>> query;    // percent-decoded names and values
  std::vector<std::pair<std::string, std::string>> headers;  // as received
  std::vector<std::string> matches;                          // the route's capture groups (matches[0]: the whole path)
  std::string body;
  std::string remote_address;

  // The first header of that name (case-insensitive), "" when absent.
  std::string Header(std::string_view name) const;
  bool HasHeader(std::string_view name) const;
  std::optional<std::string> Query(std::string_view name) const;
};

// A streamed body slice: `prefix` bytes, then `length` bytes of the response's source from
// `offset` (artifacts, multipart/byteranges parts).
struct BodySlice {
  std::string prefix;
  int64_t offset = 0;
  int64_t length = 0;
};

struct HttpResponse {
  int status = 200;
  std::vector<std::pair<std::string, std::string>> headers;
  std::string body;  // used unless `source` is set
  // A body read in chunks (at most 1 MiB each, never the whole thing in memory): the slices in
  // order; `source(offset, length)` returns up to `length` bytes (empty or an error: the
  // connection is closed, the client sees a short body).
  std::vector<BodySlice> slices;
  std::function<absl::StatusOr<std::string>(int64_t offset, int64_t length)> source;

  void SetHeader(std::string name, std::string value);  // replaces one of the same name
  void SetContent(std::string content, std::string content_type);
  int64_t ContentLength() const;
};

using HttpHandler = std::function<void(const HttpRequest&, HttpResponse&)>;

// Routes: method + a regular expression that must match the whole raw path. HEAD is served by
// the GET route (headers only). A path no route matches -> 404; a path that matches only routes
// of other methods -> 405 with Allow. Both through the fallback (default: a JSON body
// {"error", "code"}), which the gateway replaces to count the errors.
class HttpRouter {
 public:
  // allowed: the methods of the routes that match the path (empty: none matches).
  using Fallback = std::function<void(const HttpRequest&, const std::vector<std::string>& allowed, HttpResponse&)>;

  void Get(const std::string& pattern, HttpHandler handler) { Add("GET", pattern, std::move(handler)); }
  void Add(std::string method, const std::string& pattern, HttpHandler handler);
  void SetFallback(Fallback fallback) { fallback_ = std::move(fallback); }
  // Runs the matching handler (with request.matches filled) or the fallback.
  void Dispatch(HttpRequest& request, HttpResponse& response) const;

 private:
  struct Route {
    std::string method;
    std::regex pattern;
    HttpHandler handler;
  };
  std::vector<Route> routes_;
  Fallback fallback_;
};

// {"error": message, "code": code} with that status (the gateway's error shape).
void SetJsonError(HttpResponse& response, int status, std::string_view code, std::string_view message);

// Totals since start, for tests and logs.
struct HttpServerStats {
  int64_t accepted = 0;
  int64_t refused_total_cap = 0;    // 503: max_connections
  int64_t refused_address_cap = 0;  // 429: max_connections_per_address
  int64_t read_timeouts = 0;        // closed by the header, keep-alive or body deadline
  int64_t open = 0;                 // open now
};

class HttpServer {
 public:
  // `on_error`, when set, is told the status code of every answer the server itself gives
  // (408/413/429/431/503...) as an absl code, for the error counters.
  HttpServer(const HttpRouter* router, HttpLimits limits, std::function<void(absl::StatusCode)> on_error = {});
  ~HttpServer();
  HttpServer(const HttpServer&) = delete;
  HttpServer& operator=(const HttpServer&) = delete;

  // Binds host:port (port 0 picks one; host "" = all IPv4 addresses), with TLS when both PEM
  // files are given, and starts the threads. Returns the bound port.
  absl::StatusOr<int> Start(const std::string& host, int port, const std::string& tls_cert = "",
                            const std::string& tls_key = "");
  // Stops accepting, closes every connection and joins the threads. Idempotent.
  void Stop();
  HttpServerStats stats() const;

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

}  // namespace rgbd::server::http

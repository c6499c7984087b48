#include "server/http/http_server.h"

#include <spdlog/spdlog.h>

#include <array>
#include <boost/asio.hpp>
#include <boost/asio/ssl.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/ssl.hpp>
#include <chrono>
#include <mutex>
#include <nlohmann/json.hpp>
#include <thread>
#include <unordered_map>

#include "absl/strings/str_cat.h"
#include "server/http/byte_ranges.h"

namespace rgbd::server::http {
namespace {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace bhttp = boost::beast::http;
using tcp = asio::ip::tcp;
using std::chrono::milliseconds;

// A streamed body goes out in pieces of at most this size, each under send_timeout_ms.
constexpr int64_t kChunkBytes = 1 << 20;
// Longer paths are not matched against the routes (404).
constexpr size_t kMaxRoutedPathBytes = 2048;
// Pending connects the kernel queues (Linux caps it at net.core.somaxconn).
constexpr int kListenBacklog = 512;


int HexDigit(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

// application/x-www-form-urlencoded decoding of a query name or value ('+' is a space; a '%'
// without two hex digits stays as it is).
std::string DecodeQueryPart(std::string_view s) {
  std::string out;
  out.reserve(s.size());
  for (size_t i = 0; i < s.size(); ++i) {
    if (s[i] == '+') {
      out += ' ';
    } else if (s[i] == '%' && i + 2 < s.size() && HexDigit(s[i + 1]) >= 0 && HexDigit(s[i + 2]) >= 0) {
      out += static_cast<char>(HexDigit(s[i + 1]) * 16 + HexDigit(s[i + 2]));
      i += 2;
    } else {
      out += s[i];
    }
  }
  return out;
}

void ParseQuery(std::string_view query, std::vector<std::pair<std::string, std::string>>* out) {
  while (!query.empty()) {
    const size_t amp = query.find('&');
    std::string_view pair = query.substr(0, amp);
    if (!pair.empty()) {
      const size_t eq = pair.find('=');
      out->emplace_back(DecodeQueryPart(pair.substr(0, eq)),
                        eq == std::string_view::npos ? std::string() : DecodeQueryPart(pair.substr(eq + 1)));
    }
    if (amp == std::string_view::npos) break;
    query.remove_prefix(amp + 1);
  }
}

// The absl code counted for an answer the server gives itself.
absl::StatusCode CodeOf(int status) {
  switch (status) {
    case 400:
      return absl::StatusCode::kInvalidArgument;
    case 408:
      return absl::StatusCode::kDeadlineExceeded;
    case 413:
    case 429:
    case 431:
      return absl::StatusCode::kResourceExhausted;
    case 503:
      return absl::StatusCode::kUnavailable;
    default:
      return absl::StatusCode::kInternal;
  }
}

std::string_view CodeName(int status) {
  switch (status) {
    case 400:
      return "INVALID_ARGUMENT";
    case 404:
      return "NOT_FOUND";
    case 405:
      return "METHOD_NOT_ALLOWED";
    case 408:
      return "DEADLINE_EXCEEDED";
    case 413:
    case 429:
    case 431:
      return "RESOURCE_EXHAUSTED";
    case 503:
      return "UNAVAILABLE";
    default:
      return "INTERNAL";
  }
}

}  // namespace

bool HttpLimits::Check(std::string* why) const {
  if (header_timeout_ms <= 0 || keep_alive_timeout_ms <= 0 || body_timeout_ms <= 0 || send_timeout_ms <= 0) {
    *why = "the HTTP timeouts must be > 0";
    return false;
  }
  if (max_requests_per_connection < 1 || max_connections < 1 || max_connections_per_address < 1) {
    *why = "the HTTP connection limits must be >= 1";
    return false;
  }
  if (max_header_bytes < 1024 || max_body_bytes < 0) {
    *why = "max_header_bytes must be >= 1024 and max_body_bytes >= 0";
    return false;
  }
  if (threads < 1) {
    *why = "the HTTP server needs >= 1 thread";
    return false;
  }
  return true;
}

std::string HttpRequest::Header(std::string_view name) const {
  for (const auto& [key, value] : headers) {
    if (EqualsIgnoreCaseAscii(key, name)) return value;
  }
  return "";
}

bool HttpRequest::HasHeader(std::string_view name) const {
  for (const auto& header : headers) {
    if (EqualsIgnoreCaseAscii(header.first, name)) return true;
  }
  return false;
}

std::optional<std::string> HttpRequest::Query(std::string_view name) const {
  for (const auto& [key, value] : query) {
    if (key == name) return value;
  }
  return std::nullopt;
}

void HttpResponse::SetHeader(std::string name, std::string value) {
  for (auto& header : headers) {
    if (EqualsIgnoreCaseAscii(header.first, name)) {
      header.second = std::move(value);
      return;
    }
  }
  headers.emplace_back(std::move(name), std::move(value));
}

void HttpResponse::SetContent(std::string content, std::string content_type) {
  body = std::move(content);
  SetHeader("Content-Type", std::move(content_type));
}

int64_t HttpResponse::ContentLength() const {
  if (!source) return static_cast<int64_t>(body.size());
  int64_t total = 0;
  for (const BodySlice& slice : slices) total += static_cast<int64_t>(slice.prefix.size()) + slice.length;
  return total;
}

void SetJsonError(HttpResponse& response, int status, std::string_view code, std::string_view message) {
  response.status = status;
  response.source = nullptr;
  response.slices.clear();
  nlohmann::json j = {{"error", std::string(message)}, {"code", std::string(code)}};
  response.SetContent(j.dump(), "application/json");
}

void HttpRouter::Add(std::string method, const std::string& pattern, HttpHandler handler) {
  routes_.push_back({std::move(method), std::regex(pattern), std::move(handler)});
}

void HttpRouter::Dispatch(HttpRequest& request, HttpResponse& response) const {
  // HEAD is a GET whose body the server leaves out (RFC 9110 §9.3.2).
  const std::string method = request.method == "HEAD" ? "GET" : request.method;
  std::vector<std::string> allowed;
  std::smatch match;
  // libstdc++'s std::regex matches recursively, one stack frame or more per character: a path
  // near the 16 KiB header limit could exhaust a thread's stack. No route's path is this long.
  if (request.path.size() <= kMaxRoutedPathBytes) {
    for (const Route& route : routes_) {
      if (!std::regex_match(request.path, match, route.pattern)) continue;
      if (route.method != method) {
        allowed.push_back(route.method);
        continue;
      }
      request.matches.assign(match.begin(), match.end());
      route.handler(request, response);
      return;
    }
  }
  if (fallback_) return fallback_(request, allowed, response);
  if (allowed.empty()) {
    SetJsonError(response, 404, "NOT_FOUND", absl::StrCat("no route for ", request.path));
  } else {
    SetJsonError(response, 405, "METHOD_NOT_ALLOWED", absl::StrCat(request.method, " not allowed on ", request.path));
    std::string allow;
    for (const std::string& m : allowed)
      absl::StrAppend(&allow, allow.empty() ? "" : ", ", m, m == "GET" ? ", HEAD" : "");
    response.SetHeader("Allow", allow);
  }
}

struct HttpServer::Impl {
  Impl(const HttpRouter* r, HttpLimits l, std::function<void(absl::StatusCode)> e)
      : router(r), limits(l), on_error(std::move(e)) {}

  const HttpRouter* router;
  const HttpLimits limits;
  const std::function<void(absl::StatusCode)> on_error;

  // Declared before the io_context: the connections its pending handlers own release their
  // address slot (mutex, map) and use the TLS context while it destroys them.
  mutable std::mutex mutex;
  std::unordered_map<std::string, int> open_per_address;
  HttpServerStats counts;
  std::optional<asio::ssl::context> tls;

  asio::io_context ioc;
  std::optional<tcp::acceptor> acceptor;
  std::optional<asio::steady_timer> accept_retry;
  std::vector<std::thread> threads;
  std::atomic<bool> stopping{false};

  // 0 when the connection may open (its slot is taken), else the status that refuses it.
  int Admit(const std::string& address) {
    std::lock_guard lock(mutex);
    if (counts.open >= limits.max_connections) {
      ++counts.refused_total_cap;
      return 503;
    }
    int& mine = open_per_address[address];
    if (mine >= limits.max_connections_per_address) {
      ++counts.refused_address_cap;
      return 429;
    }
    ++mine;
    ++counts.open;
    ++counts.accepted;
    return 0;
  }
  void Release(const std::string& address) {
    std::lock_guard lock(mutex);
    --counts.open;
    auto it = open_per_address.find(address);
    if (it != open_per_address.end() && --it->second <= 0) open_per_address.erase(it);
  }
  void CountTimeout() {
    std::lock_guard lock(mutex);
    ++counts.read_timeouts;
  }
  void CountError(int status) {
    if (on_error) on_error(CodeOf(status));
  }

  void Accept();
  void OnAccept(tcp::socket socket);
  void Refuse(tcp::socket socket, int status);
};

namespace {

template <class Stream>
class Connection : public std::enable_shared_from_this<Connection<Stream>> {
 public:
  static constexpr bool kTls = !std::is_same_v<Stream, beast::tcp_stream>;

  template <class... Args>
  Connection(HttpServer::Impl& server, std::string address, Args&&... args)
      : server_(server), limits_(server.limits), address_(std::move(address)), stream_(std::forward<Args>(args)...) {}
  ~Connection() { server_.Release(address_); }

  void Start() {
    asio::dispatch(stream_.get_executor(), [self = this->shared_from_this()] { self->Run(); });
  }

 private:
  beast::tcp_stream& Lowest() { return beast::get_lowest_layer(stream_); }
  template <class F>
  auto Bind(F f) {
    return beast::bind_front_handler(f, this->shared_from_this());
  }

  void Run() {
    // One deadline from accept to the end of the first request's headers, TLS handshake
    // included: a client that trickles bytes cannot stretch it, unlike a per-recv timeout.
    Lowest().expires_after(milliseconds(limits_.header_timeout_ms));
    if constexpr (kTls) {
      stream_.async_handshake(asio::ssl::stream_base::server, Bind(&Connection::OnHandshake));
    } else {
      ReadRequest();
    }
  }

  void OnHandshake(beast::error_code ec) {
    if (ec) {
      if (ec == beast::error::timeout) server_.CountTimeout();
      return;
    }
    ReadRequest();
  }

  void ReadRequest() {
    parser_.emplace();
    parser_->header_limit(static_cast<uint32_t>(limits_.max_header_bytes));
    parser_->body_limit(static_cast<uint64_t>(limits_.max_body_bytes));
    bhttp::async_read_header(stream_, buffer_, *parser_, Bind(&Connection::OnHeader));
  }

  void OnHeader(beast::error_code ec, size_t) {
    if (ec) return OnReadError(ec);
    if (parser_->is_done()) return Handle();
    Lowest().expires_after(milliseconds(limits_.body_timeout_ms));
    bhttp::async_read(stream_, buffer_, *parser_, Bind(&Connection::OnBody));
  }

  void OnBody(beast::error_code ec, size_t) {
    if (ec) return OnReadError(ec);
    Handle();
  }

  void OnReadError(beast::error_code ec) {
    // On a timeout beast::tcp_stream has closed the socket already: no answer (a client that
    // is this slow would not read one either).
    if (ec == beast::error::timeout) return server_.CountTimeout();
    if (ec == bhttp::error::end_of_stream || ec == bhttp::error::partial_message) return Close();
    if (ec == bhttp::error::header_limit) return SendError(431, "request headers too large");
    if (ec == bhttp::error::body_limit) return SendError(413, "request body too large");
    if (ec.category() == bhttp::make_error_code(bhttp::error::bad_method).category()) {
      return SendError(400, "malformed request");
    }
    // Socket errors (reset, TLS failures): nothing to answer.
  }

  void SendError(int status, std::string_view message) {
    server_.CountError(status);
    keep_alive_ = false;
    head_ = false;
    response_ = HttpResponse{};
    SetJsonError(response_, status, CodeName(status), message);
    Send();
  }

  void Handle() {
    auto& message = parser_->get();
    HttpRequest request;
    request.method = std::string(message.method_string());
    request.target = std::string(message.target());
    const size_t question = request.target.find('?');
    request.path = request.target.substr(0, question);
    if (question != std::string::npos)
      ParseQuery(std::string_view(request.target).substr(question + 1), &request.query);
    for (const auto& field : message) request.headers.emplace_back(field.name_string(), field.value());
    request.body = std::move(message.body());
    request.remote_address = address_;
    version_ = message.version();
    ++served_;
    keep_alive_ = message.keep_alive() && served_ < limits_.max_requests_per_connection && !server_.stopping;
    head_ = request.method == "HEAD";
    response_ = HttpResponse{};
    try {
      server_.router->Dispatch(request, response_);
    } catch (const std::exception& e) {
      spdlog::error("HTTP {} {}: {}", request.method, request.path, e.what());
      response_ = HttpResponse{};
      SetJsonError(response_, 500, "INTERNAL", "internal error");
    }
    Send();
  }

  void Send() {
    header_.emplace();
    bhttp::response<bhttp::buffer_body>& res = *header_;
    res.version(version_);
    res.result(static_cast<unsigned>(response_.status));
    for (const auto& [name, value] : response_.headers) res.insert(name, value);
    res.keep_alive(keep_alive_);
    const int status = response_.status;
    // 1xx, 204 and 304 carry no body (RFC 9110 §6.4.1).
    const bool bodyless = status < 200 || status == 204 || status == 304;
    if (!bodyless) res.content_length(static_cast<uint64_t>(response_.ContentLength()));
    send_body_ = !bodyless && !head_;
    res.body().data = nullptr;
    res.body().size = 0;
    res.body().more = send_body_;
    serializer_.emplace(res);
    slice_ = 0;
    prefix_sent_ = false;
    slice_done_ = 0;
    inline_sent_ = false;
    Lowest().expires_after(milliseconds(limits_.send_timeout_ms));
    bhttp::async_write_header(stream_, *serializer_, Bind(&Connection::OnHeaderSent));
  }

  void OnHeaderSent(beast::error_code ec, size_t) {
    if (ec) return;
    if (!send_body_) return Finish();
    NextChunk();
  }

  // The next piece of the body into chunk_ (empty: the body is complete).
  bool FillChunk() {
    chunk_.clear();
    if (!response_.source) {
      if (!inline_sent_) chunk_ = std::move(response_.body);
      inline_sent_ = true;
      return true;
    }
    while (chunk_.empty() && slice_ < response_.slices.size()) {
      const BodySlice& slice = response_.slices[slice_];
      if (!prefix_sent_) {
        chunk_ = slice.prefix;
        prefix_sent_ = true;
      } else if (slice_done_ < slice.length) {
        const int64_t want = std::min(kChunkBytes, slice.length - slice_done_);
        auto data = response_.source(slice.offset + slice_done_, want);
        if (!data.ok() || data->empty()) {
          spdlog::warn("HTTP body read failed at {}: {}", slice.offset + slice_done_,
                       data.ok() ? "no data" : data.status().ToString());
          return false;
        }
        if (static_cast<int64_t>(data->size()) > want) data->resize(static_cast<size_t>(want));
        slice_done_ += static_cast<int64_t>(data->size());
        chunk_ = *std::move(data);
      } else {
        ++slice_;
        prefix_sent_ = false;
        slice_done_ = 0;
      }
    }
    return true;
  }

  void NextChunk() {
    // A failed read ends the connection: the client sees fewer bytes than Content-Length.
    if (!FillChunk()) return;
    auto& body = header_->body();
    body.data = chunk_.empty() ? nullptr : chunk_.data();
    body.size = chunk_.size();
    body.more = !chunk_.empty();
    Lowest().expires_after(milliseconds(limits_.send_timeout_ms));
    bhttp::async_write(stream_, *serializer_, Bind(&Connection::OnChunkSent));
  }

  void OnChunkSent(beast::error_code ec, size_t) {
    if (ec == bhttp::error::need_buffer) ec = {};  // the chunk is out; the serializer wants more
    if (ec) return;
    if (!serializer_->is_done()) return NextChunk();
    Finish();
  }

  void Finish() {
    serializer_.reset();
    header_.reset();
    response_ = HttpResponse{};
    if (!keep_alive_) return Close();
    Lowest().expires_after(milliseconds(limits_.keep_alive_timeout_ms));
    ReadRequest();
  }

  void Close() {
    if constexpr (kTls) {
      Lowest().expires_after(std::chrono::seconds(1));
      stream_.async_shutdown([self = this->shared_from_this()](beast::error_code) {});
    } else {
      beast::error_code ec;
      Lowest().socket().shutdown(tcp::socket::shutdown_send, ec);
      // Lingering close: drop what the client still sends for up to a second, so that closing
      // with unread bytes (a refused body, a big header) does not reset the connection before
      // the client has read the answer.
      Lowest().expires_after(std::chrono::seconds(1));
      Drain();
    }
  }

  void Drain() {
    Lowest().async_read_some(asio::buffer(drain_), [self = this->shared_from_this()](beast::error_code ec, size_t) {
      if (!ec) self->Drain();
    });
  }

  HttpServer::Impl& server_;
  const HttpLimits& limits_;
  const std::string address_;
  Stream stream_;
  beast::flat_buffer buffer_;
  std::optional<bhttp::request_parser<bhttp::string_body>> parser_;
  int served_ = 0;
  unsigned version_ = 11;
  bool keep_alive_ = false;
  bool head_ = false;
  bool send_body_ = false;
  HttpResponse response_;
  std::optional<bhttp::response<bhttp::buffer_body>> header_;
  std::optional<bhttp::response_serializer<bhttp::buffer_body>> serializer_;
  std::string chunk_;
  size_t slice_ = 0;
  bool prefix_sent_ = false;
  int64_t slice_done_ = 0;
  bool inline_sent_ = false;
  std::array<char, 4096> drain_;
};

}  // namespace

void HttpServer::Impl::Accept() {
  acceptor->async_accept(asio::make_strand(ioc), [this](beast::error_code ec, tcp::socket socket) {
    if (stopping) return;
    if (ec) {
      // Out of descriptors (EMFILE) and the like: wait a little instead of spinning.
      spdlog::warn("HTTP accept: {}", ec.message());
      accept_retry->expires_after(milliseconds(50));
      accept_retry->async_wait([this](beast::error_code) {
        if (!stopping) Accept();
      });
      return;
    }
    OnAccept(std::move(socket));
    Accept();
  });
}

void HttpServer::Impl::OnAccept(tcp::socket socket) {
  beast::error_code ec;
  const auto remote = socket.remote_endpoint(ec);
  if (ec) return;
  std::string address = remote.address().to_string();
  if (const int refused = Admit(address); refused != 0) return Refuse(std::move(socket), refused);
  socket.set_option(tcp::no_delay(true), ec);  // headers and body leave without waiting for ACKs
  if (tls) {
    using TlsStream = beast::ssl_stream<beast::tcp_stream>;
    std::make_shared<Connection<TlsStream>>(*this, std::move(address), std::move(socket), *tls)->Start();
  } else {
    std::make_shared<Connection<beast::tcp_stream>>(*this, std::move(address), std::move(socket))->Start();
  }
}

// A connection past a cap gets its answer in one non-blocking write (a fresh socket's send
// buffer takes it) and is closed: no state, no thread, no timer is spent on it. Over TLS it is
// closed without an answer (a handshake would cost more than the connection is allowed).
void HttpServer::Impl::Refuse(tcp::socket socket, int status) {
  CountError(status);
  beast::error_code ec;
  if (!tls) {
    HttpResponse response;
    SetJsonError(response, status, CodeName(status),
                 status == 429 ? "too many connections from this address" : "too many connections");
    const std::string text =
        absl::StrCat("HTTP/1.1 ", status, status == 429 ? " Too Many Requests" : " Service Unavailable",
                     "\r\nContent-Type: application/json\r\nContent-Length: ", response.body.size(),
                     "\r\nRetry-After: 1\r\nConnection: close\r\n\r\n", response.body);
    socket.non_blocking(true, ec);
    socket.write_some(asio::buffer(text), ec);
    // Read what the client already sent, so the close is a FIN and not a reset that could
    // destroy the answer before the client reads it.
    char sink[4096];
    while (socket.available(ec) > 0 && !ec) socket.read_some(asio::buffer(sink), ec);
    socket.shutdown(tcp::socket::shutdown_send, ec);
  }
  socket.close(ec);
}

HttpServer::HttpServer(const HttpRouter* router, HttpLimits limits, std::function<void(absl::StatusCode)> on_error)
    : impl_(std::make_unique<Impl>(router, limits, std::move(on_error))) {}

HttpServer::~HttpServer() { Stop(); }

absl::StatusOr<int> HttpServer::Start(const std::string& host, int port, const std::string& tls_cert,
                                      const std::string& tls_key) {
  Impl& s = *impl_;
  std::string why;
  if (!s.limits.Check(&why)) return absl::InvalidArgumentError(why);
  beast::error_code ec;
  if (!tls_cert.empty() || !tls_key.empty()) {
    s.tls.emplace(asio::ssl::context::tls_server);
    s.tls->set_options(asio::ssl::context::default_workarounds | asio::ssl::context::no_sslv2 |
                       asio::ssl::context::no_sslv3 | asio::ssl::context::no_tlsv1 | asio::ssl::context::no_tlsv1_1);
    s.tls->use_certificate_chain_file(tls_cert, ec);
    if (!ec) s.tls->use_private_key_file(tls_key, asio::ssl::context::pem, ec);
    if (ec)
      return absl::InvalidArgumentError(
          absl::StrCat("cannot set up HTTP TLS (", tls_cert, ", ", tls_key, "): ", ec.message()));
  }
  std::string name = host;
  if (name.size() >= 2 && name.front() == '[' && name.back() == ']') name = name.substr(1, name.size() - 2);
  tcp::endpoint endpoint;
  if (name.empty()) {
    endpoint = tcp::endpoint(asio::ip::address_v4::any(), static_cast<uint16_t>(port));
  } else {
    const auto address = asio::ip::make_address(name, ec);
    if (!ec) {
      endpoint = tcp::endpoint(address, static_cast<uint16_t>(port));
    } else {
      tcp::resolver resolver(s.ioc);
      auto results = resolver.resolve(name, std::to_string(port), ec);
      if (ec || results.empty()) return absl::UnavailableError(absl::StrCat("cannot resolve HTTP host ", host));
      endpoint = results.begin()->endpoint();
    }
  }
  s.acceptor.emplace(s.ioc);
  s.acceptor->open(endpoint.protocol(), ec);
  if (!ec) s.acceptor->set_option(asio::socket_base::reuse_address(true), ec);
  if (!ec) s.acceptor->bind(endpoint, ec);
  if (!ec) s.acceptor->listen(kListenBacklog, ec);
  if (ec) return absl::UnavailableError(absl::StrCat("cannot bind HTTP ", host, ":", port, ": ", ec.message()));
  const int bound = s.acceptor->local_endpoint().port();
  s.accept_retry.emplace(s.ioc);
  s.Accept();
  for (int i = 0; i < s.limits.threads; ++i) s.threads.emplace_back([&s] { s.ioc.run(); });
  return bound;
}

void HttpServer::Stop() {
  Impl& s = *impl_;
  if (s.stopping.exchange(true)) return;
  s.ioc.stop();
  for (auto& thread : s.threads) thread.join();
  s.threads.clear();
  beast::error_code ec;
  if (s.acceptor) s.acceptor->close(ec);
}

HttpServerStats HttpServer::stats() const {
  std::lock_guard lock(impl_->mutex);
  return impl_->counts;
}

}  // namespace rgbd::server::http

// The HTTP gateway against hostile clients on loopback (issue 26): slow-header clients
// (slowloris) while /healthz must keep answering, the connection caps and keep-alive limits,
// RFC 9110 Range requests on real artifacts (the cases that broke cpp-httplib's range code),
// and routing (JSON 404 / 405, a percent-encoded '/' in a job id). Requests go through raw
// sockets so a broken answer (an absurd Content-Length, a never-closed connection) is seen as
// it is and bounded in time and bytes.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <map>
#include <nlohmann/json.hpp>
#include <thread>

#include "absl/strings/str_cat.h"
#include "tests/integration/server_test_util.h"

namespace rgbd::server::testing {
namespace {

using Clock = std::chrono::steady_clock;

double MillisSince(Clock::time_point start) {
  return std::chrono::duration<double, std::milli>(Clock::now() - start).count();
}

// A TCP connection to 127.0.0.1:port with a receive timeout; -1 on failure.
int Connect(int port, int timeout_ms = 5000) {
  int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) return -1;
  timeval timeout{timeout_ms / 1000, (timeout_ms % 1000) * 1000};
  ::setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &timeout, sizeof(timeout));
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(port));
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0) {
    ::close(fd);
    return -1;
  }
  return fd;
}

bool SendAll(int fd, const std::string& bytes) {
  size_t sent = 0;
  while (sent < bytes.size()) {
    ssize_t n = ::send(fd, bytes.data() + sent, bytes.size() - sent, MSG_NOSIGNAL);
    if (n <= 0) return false;
    sent += static_cast<size_t>(n);
  }
  return true;
}

struct RawResponse {
  int status = 0;                              // 0: no status line arrived
  std::map<std::string, std::string> headers;  // names lower-cased
  std::string body;                            // at most max_body bytes of it
  std::string content_length;                  // as sent ("" when absent)
  std::string Header(const std::string& lower_name) const {
    auto it = headers.find(lower_name);
    return it == headers.end() ? "" : it->second;
  }
};

// Reads one response from `fd`: the head, then min(Content-Length, max_body) body bytes (or
// until the peer closes when there is no Content-Length). `head_only` for HEAD and 304.
RawResponse ReadResponse(int fd, size_t max_body = 8 << 20, bool head_only = false) {
  RawResponse r;
  std::string data;
  char buffer[65536];
  size_t head_end = std::string::npos;
  while ((head_end = data.find("\r\n\r\n")) == std::string::npos) {
    ssize_t n = ::recv(fd, buffer, sizeof(buffer), 0);
    if (n <= 0) return r;
    data.append(buffer, static_cast<size_t>(n));
    if (data.size() > (1 << 20)) return r;
  }
  std::string head = data.substr(0, head_end);
  data.erase(0, head_end + 4);
  std::istringstream lines(head);
  std::string line;
  std::getline(lines, line);
  if (line.rfind("HTTP/1.", 0) == 0 && line.size() >= 12) r.status = std::atoi(line.c_str() + 9);
  while (std::getline(lines, line)) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    const size_t colon = line.find(':');
    if (colon == std::string::npos) continue;
    std::string name = line.substr(0, colon);
    std::transform(name.begin(), name.end(), name.begin(), ::tolower);
    std::string value = line.substr(colon + 1);
    while (!value.empty() && value.front() == ' ') value.erase(0, 1);
    r.headers[name] = value;
  }
  if (head_only) return r;
  const bool has_length = r.headers.count("content-length") > 0;
  r.content_length = has_length ? r.Header("content-length") : "";
  const uint64_t declared = has_length ? std::strtoull(r.content_length.c_str(), nullptr, 10) : UINT64_MAX;
  const uint64_t want = std::min<uint64_t>(declared, max_body);
  r.body = data.substr(0, std::min<uint64_t>(data.size(), want));
  while (r.body.size() < want) {
    ssize_t n = ::recv(fd, buffer, std::min<size_t>(sizeof(buffer), want - r.body.size()), 0);
    if (n <= 0) break;
    r.body.append(buffer, static_cast<size_t>(n));
  }
  return r;
}

// One request on a fresh connection (closed afterwards).
RawResponse Exchange(int port, const std::string& request, size_t max_body = 8 << 20, bool head_only = false) {
  int fd = Connect(port);
  if (fd < 0) return {};
  RawResponse r;
  if (SendAll(fd, request)) r = ReadResponse(fd, max_body, head_only);
  ::close(fd);
  return r;
}

std::string Get(const std::string& path, const std::string& token = "", const std::string& extra = "") {
  std::string request = absl::StrCat("GET ", path, " HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n");
  if (!token.empty()) absl::StrAppend(&request, "Authorization: Bearer ", token, "\r\n");
  return absl::StrCat(request, extra, "\r\n");
}

// Whether the server closed `fd` (recv gives EOF or a reset) within `timeout_ms`.
bool ClosedByPeer(int fd, int timeout_ms) {
  const auto start = Clock::now();
  char buffer[4096];
  while (MillisSince(start) < timeout_ms) {
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, 50) <= 0) continue;
    ssize_t n = ::recv(fd, buffer, sizeof(buffer), MSG_DONTWAIT);
    if (n == 0) return true;
    if (n < 0 && errno != EAGAIN && errno != EWOULDBLOCK) return true;
  }
  return false;
}

class HttpTest : public ServerFixture {
 protected:
  // A succeeded job of client_token_ with the given artifacts (name -> bytes); returns its id.
  std::string JobWithArtifacts(const std::map<std::string, std::string>& artifacts) {
    const auto& tum = TumFrames(1);
    std::string session = CreateSession(1, client_token_);
    EXPECT_TRUE(Stream(*capture_, client_token_, {ToFrame(session, 0, tum[0])}).status.ok());
    v1::CommitSessionRequest commit;
    commit.set_session_id(session);
    v1::CommitSessionResponse committed;
    EXPECT_TRUE(capture_->CommitSession(Ctx(client_token_).get(), commit, &committed).ok());
    v1::LeaseJobRequest lease_request;
    lease_request.set_wait_ms(2000);
    v1::LeaseJobResponse lease;
    EXPECT_TRUE(worker_->LeaseJob(Ctx(worker_token_).get(), lease_request, &lease).ok());
    EXPECT_TRUE(lease.leased());
    for (const auto& [name, content] : artifacts) {
      v1::UploadArtifactResponse uploaded;
      auto ctx = Ctx(worker_token_);
      auto writer = worker_->UploadArtifact(ctx.get(), &uploaded);
      constexpr size_t kChunk = 512 * 1024;
      for (size_t offset = 0; offset < content.size(); offset += kChunk) {
        v1::UploadArtifactRequest m;
        if (offset == 0) {
          m.set_job_id(lease.job().job_id());
          m.set_lease_id(lease.lease_id());
          m.set_name(name);
        }
        m.set_data(content.substr(offset, kChunk));
        if (offset + kChunk >= content.size()) m.set_xxh64(codec::Xxh64(content));
        EXPECT_TRUE(writer->Write(m));
      }
      writer->WritesDone();
      EXPECT_TRUE(writer->Finish().ok()) << name;
    }
    v1::CompleteJobRequest complete;
    complete.set_job_id(lease.job().job_id());
    complete.set_lease_id(lease.lease_id());
    v1::Job done;
    EXPECT_TRUE(worker_->CompleteJob(Ctx(worker_token_).get(), complete, &done).ok());
    return committed.job_id();
  }
  int port() const { return app_->http_port(); }
};

std::string Pattern(size_t size, int seed) {
  std::string s(size, '\0');
  for (size_t i = 0; i < size; ++i) s[i] = static_cast<char>(((i + seed) * 7919) >> 3);
  return s;
}

// 200 connections that each send the request line and then one header line every 300 ms
// (defect 1: with cpp-httplib, 140 such clients held all 128 threads and /healthz timed out;
// none was ever closed). Now /healthz answers at once while they trickle, and the server
// closes every one of them at its header deadline.
TEST_F(HttpTest, SlowHeaderClientsDoNotStopHealthzAndAreClosedAtTheHeaderDeadline) {
  ServerOptions options;
  options.http_gateway.limits.header_timeout_ms = 1500;
  options.http_gateway.limits.max_connections_per_address = 1000;  // all of them come from 127.0.0.1
  StartServer(options);
  constexpr int kSlow = 200;
  std::vector<int> slow;
  const auto opened = Clock::now();
  for (int i = 0; i < kSlow; ++i) {
    int fd = Connect(port());
    ASSERT_GE(fd, 0) << i;
    ASSERT_TRUE(SendAll(fd, "GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n"));
    slow.push_back(fd);
  }
  std::atomic<bool> trickling{true};
  std::thread trickle([&] {
    for (int line = 0; trickling; ++line) {
      const std::string header = absl::StrCat("X-Slow-", line, ": 1\r\n");
      for (int fd : slow) (void)::send(fd, header.data(), header.size(), MSG_NOSIGNAL);
      std::this_thread::sleep_for(std::chrono::milliseconds(300));
    }
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(400));  // they are all trickling now
  std::vector<double> probe_ms;
  for (int i = 0; i < 10 && MillisSince(opened) < 1300; ++i) {
    const auto start = Clock::now();
    const RawResponse health = Exchange(port(), Get("/healthz"));
    probe_ms.push_back(MillisSince(start));
    EXPECT_EQ(health.status, 200);
    EXPECT_EQ(health.body, "ok\n");
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  ASSERT_GE(probe_ms.size(), 5u);
  std::sort(probe_ms.begin(), probe_ms.end());
  const double p90 = probe_ms[(probe_ms.size() * 9) / 10 - 1];
  std::printf("healthz under %d slow connections: median %.1f ms, p90 %.1f ms, max %.1f ms\n", kSlow,
              probe_ms[probe_ms.size() / 2], p90, probe_ms.back());
  EXPECT_LT(p90, 100.0);
  // Past the 1.5 s header deadline every slow connection is closed by the server, although
  // each one keeps sending.
  int closed = 0;
  for (int fd : slow) closed += ClosedByPeer(fd, std::max(1, static_cast<int>(3000 - MillisSince(opened))));
  trickling = false;
  trickle.join();
  EXPECT_EQ(closed, kSlow);
  for (int fd : slow) ::close(fd);
  std::printf("closed %d of %d slow connections within %.0f ms of opening them\n", closed, kSlow, MillisSince(opened));
}

TEST_F(HttpTest, ConnectionsPastTheCapsAreRefused) {
  ServerOptions options;
  options.http_gateway.limits.max_connections_per_address = 4;
  StartServer(options);
  std::vector<int> idle;
  for (int i = 0; i < 4; ++i) idle.push_back(Connect(port()));
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  // The fifth from the same address: 429 and closed.
  int fifth = Connect(port());
  ASSERT_GE(fifth, 0);
  const RawResponse refused = ReadResponse(fifth);
  EXPECT_EQ(refused.status, 429);
  EXPECT_EQ(refused.Header("connection"), "close");
  EXPECT_EQ(nlohmann::json::parse(refused.body)["code"], "RESOURCE_EXHAUSTED");
  ::close(fifth);
  // Once one of the four goes, a new connection is served again.
  ::close(idle.back());
  idle.pop_back();
  int status = 0;
  for (int attempt = 0; attempt < 20 && status != 200; ++attempt) {
    status = Exchange(port(), Get("/healthz")).status;
    if (status != 200) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  EXPECT_EQ(status, 200);
  for (int fd : idle) ::close(fd);
}

TEST_F(HttpTest, ConnectionsPastTheTotalCapGet503) {
  ServerOptions options;
  options.http_gateway.limits.max_connections = 3;
  StartServer(options);
  std::vector<int> idle;
  for (int i = 0; i < 3; ++i) idle.push_back(Connect(port()));
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  int fourth = Connect(port());
  const RawResponse refused = ReadResponse(fourth);
  EXPECT_EQ(refused.status, 503);
  EXPECT_EQ(refused.Header("retry-after"), "1");
  ::close(fourth);
  for (int fd : idle) ::close(fd);
}

TEST_F(HttpTest, KeepAliveConnectionsEndAfterTheirRequestCountAndIdleTimeout) {
  ServerOptions options;
  options.http_gateway.limits.max_requests_per_connection = 3;
  options.http_gateway.limits.keep_alive_timeout_ms = 400;
  StartServer(options);
  int fd = Connect(port());
  const std::string request = "GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n";
  for (int i = 1; i <= 3; ++i) {
    ASSERT_TRUE(SendAll(fd, request));
    const RawResponse r = ReadResponse(fd);
    EXPECT_EQ(r.status, 200) << i;
    // HTTP/1.1 is persistent unless a side says "close" (RFC 9112 §9.3).
    if (i < 3) {
      EXPECT_NE(r.Header("connection"), "close") << i;
    } else {
      EXPECT_EQ(r.Header("connection"), "close");
    }
  }
  EXPECT_TRUE(ClosedByPeer(fd, 1000));
  ::close(fd);
  // An idle keep-alive connection is closed after keep_alive_timeout_ms.
  fd = Connect(port());
  ASSERT_TRUE(SendAll(fd, request));
  EXPECT_EQ(ReadResponse(fd).status, 200);
  const auto idle_from = Clock::now();
  EXPECT_TRUE(ClosedByPeer(fd, 2000));
  EXPECT_GE(MillisSince(idle_from), 300);
  ::close(fd);
}

TEST_F(HttpTest, OversizedHeadersAndBodiesAreRefused) {
  StartServer();
  const RawResponse big_header = Exchange(port(), Get("/healthz", "", "X-Big: " + std::string(20000, 'a') + "\r\n"));
  EXPECT_EQ(big_header.status, 431);
  const RawResponse big_body = Exchange(
      port(),
      absl::StrCat("POST /healthz HTTP/1.1\r\nHost: x\r\nContent-Length: 200000\r\n\r\n", std::string(200000, 'b')));
  EXPECT_EQ(big_body.status, 413);
  EXPECT_EQ(Exchange(port(), "NOT HTTP AT ALL\r\n\r\n").status, 400);
}

// Defects 2 and 3, RFC 9110 §14: every answer is a clamped 206, a 416 with bytes */SIZE, or a
// 200 with the whole artifact, and no answer is longer than the artifact plus part headers.
TEST_F(HttpTest, RangeRequestsFollowRfc9110) {
  StartServer();
  const std::string small = Pattern(1021, 1);
  const std::string big = Pattern(1 << 20, 2);
  const std::string job = JobWithArtifacts({{"small.txt", small}, {"mesh.ply", big}});
  const std::string small_path = "/v1/jobs/" + job + "/artifacts/small.txt";
  const std::string big_path = "/v1/jobs/" + job + "/artifacts/mesh.ply";
  auto ranged = [&](const std::string& path, const std::string& range) {
    return Exchange(port(), Get(path, client_token_, "Range: " + range + "\r\n"), 4 << 20);
  };

  for (const char* unsatisfiable : {"bytes=999999999-", "bytes=1021-", "bytes=-0", "bytes=1021-2000,5000-"}) {
    const RawResponse r = ranged(small_path, unsatisfiable);
    EXPECT_EQ(r.status, 416) << unsatisfiable;
    EXPECT_EQ(r.Header("content-range"), "bytes */1021") << unsatisfiable;
  }
  RawResponse r = ranged(small_path, "bytes=0-99999999");
  EXPECT_EQ(r.status, 206);
  EXPECT_EQ(r.Header("content-range"), "bytes 0-1020/1021");
  EXPECT_EQ(r.content_length, "1021");
  EXPECT_EQ(r.body, small);
  r = ranged(small_path, "bytes=-100");
  EXPECT_EQ(r.status, 206);
  EXPECT_EQ(r.Header("content-range"), "bytes 921-1020/1021");
  EXPECT_EQ(r.body, small.substr(921));
  r = ranged(small_path, "bytes=-5000");
  EXPECT_EQ(r.Header("content-range"), "bytes 0-1020/1021");
  r = ranged(small_path, "bytes=1000-");
  EXPECT_EQ(r.Header("content-range"), "bytes 1000-1020/1021");
  EXPECT_EQ(r.body, small.substr(1000));
  // Open-ended multi-ranges coalesce into one.
  r = ranged(small_path, "bytes=0-,0-,10-");
  EXPECT_EQ(r.status, 206);
  EXPECT_EQ(r.Header("content-range"), "bytes 0-1020/1021");
  EXPECT_EQ(r.body, small);

  // Two separate ranges: multipart/byteranges with exactly the declared length.
  r = ranged(small_path, "bytes=0-9, 100-109");
  ASSERT_EQ(r.status, 206);
  const std::string type = r.Header("content-type");
  ASSERT_EQ(type.rfind("multipart/byteranges; boundary=", 0), 0u) << type;
  const std::string boundary = type.substr(type.find('=') + 1);
  EXPECT_EQ(std::to_string(r.body.size()), r.content_length);
  EXPECT_EQ(r.body,
            absl::StrCat("\r\n--", boundary,
                         "\r\nContent-Type: text/plain; charset=utf-8\r\nContent-Range: bytes 0-9/1021\r\n\r\n",
                         small.substr(0, 10), "\r\n--", boundary,
                         "\r\nContent-Type: text/plain; charset=utf-8\r\nContent-Range: bytes 100-109/1021\r\n\r\n",
                         small.substr(100, 10), "\r\n--", boundary, "--\r\n"));

  // 700 overlapping ranges (defect 2: 8 MiB became 5.87 GB): one range, the artifact's size.
  std::string overlapping = "bytes=";
  for (int i = 0; i < 700; ++i) absl::StrAppend(&overlapping, i ? "," : "", i, "-", big.size() - 1);
  const auto start = Clock::now();
  r = ranged(big_path, overlapping);
  EXPECT_EQ(r.status, 206);
  EXPECT_EQ(r.Header("content-range"), absl::StrCat("bytes 0-", big.size() - 1, "/", big.size()));
  EXPECT_EQ(r.content_length, std::to_string(big.size()));
  EXPECT_EQ(r.body, big);
  EXPECT_LT(MillisSince(start), 2000);
  // 700 separate ranges: more than 8 after coalescing, so the Range is ignored (200, whole).
  std::string separate = "bytes=";
  for (int i = 0; i < 700; ++i) absl::StrAppend(&separate, i ? "," : "", 2 * i, "-", 2 * i);
  r = ranged(big_path, separate);
  EXPECT_EQ(r.status, 200);
  EXPECT_EQ(r.content_length, std::to_string(big.size()));
  EXPECT_EQ(r.body, big);
  // Eight separate ranges are served as eight parts, well under the artifact's size.
  r = ranged(big_path, "bytes=0-0,10-10,20-20,30-30,40-40,50-50,60-60,70-70");
  EXPECT_EQ(r.status, 206);
  EXPECT_LT(r.body.size(), 2000u);

  // Malformed or foreign ranges are ignored: 200 with everything.
  for (const char* ignored : {"bytes=5-4", "items=0-5", "bytes=abc", "bytes="}) {
    r = ranged(small_path, ignored);
    EXPECT_EQ(r.status, 200) << ignored;
    EXPECT_EQ(r.body, small) << ignored;
  }
  // If-Range: another validator means the whole artifact; its own ETag keeps the range.
  r = Exchange(port(), Get(small_path, client_token_));
  const std::string etag = r.Header("etag");
  ASSERT_FALSE(etag.empty());
  r = Exchange(port(), Get(small_path, client_token_, "Range: bytes=0-9\r\nIf-Range: \"0000000000000000\"\r\n"));
  EXPECT_EQ(r.status, 200);
  r = Exchange(port(), Get(small_path, client_token_, "Range: bytes=0-9\r\nIf-Range: " + etag + "\r\n"));
  EXPECT_EQ(r.status, 206);
  EXPECT_EQ(r.body, small.substr(0, 10));
  r = Exchange(port(), Get(small_path, client_token_, "If-None-Match: " + etag + "\r\n"), 0, true);
  EXPECT_EQ(r.status, 304);
  // HEAD: the GET's headers, no body, no range.
  r = Exchange(port(),
               absl::StrCat("HEAD ", small_path, " HTTP/1.1\r\nHost: x\r\nConnection: close\r\nAuthorization: Bearer ",
                            client_token_, "\r\nRange: bytes=0-9\r\n\r\n"),
               0, true);
  EXPECT_EQ(r.status, 200);
  EXPECT_EQ(r.Header("content-length"), "1021");
}

// Unmatched routes answer the gateway's JSON error; routes match the raw path, so "%2f" in a
// job id is not a '/' and cannot reach another resource.
TEST_F(HttpTest, UnmatchedRoutesAreJson404AndEncodedSlashesDoNotRoute) {
  StartServer();
  const std::string job = JobWithArtifacts({{"small.txt", Pattern(100, 3)}});
  RawResponse r = Exchange(port(), Get("/no/such/route"));
  EXPECT_EQ(r.status, 404);
  EXPECT_EQ(r.Header("content-type"), "application/json");
  EXPECT_EQ(nlohmann::json::parse(r.body)["code"], "NOT_FOUND");
  r = Exchange(port(), "DELETE /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n");
  EXPECT_EQ(r.status, 405);
  EXPECT_EQ(r.Header("allow"), "GET, HEAD");
  EXPECT_EQ(nlohmann::json::parse(r.body)["code"], "UNIMPLEMENTED");
  // The artifact list and the artifact exist...
  EXPECT_EQ(Exchange(port(), Get("/v1/jobs/" + job + "/artifacts", client_token_)).status, 200);
  EXPECT_EQ(Exchange(port(), Get("/v1/jobs/" + job + "/artifacts/small.txt", client_token_)).status, 200);
  // ...but not through an encoded slash.
  for (const std::string& path : {"/v1/jobs/" + job + "%2fartifacts", "/v1/jobs/" + job + "%2Fartifacts%2Fsmall.txt",
                                  "/v1/jobs/" + job + "/artifacts%2fsmall.txt", "/v1/jobs%2f" + job}) {
    r = Exchange(port(), Get(path, client_token_));
    EXPECT_EQ(r.status, 404) << path;
    EXPECT_EQ(nlohmann::json::parse(r.body, nullptr, false).value("code", ""), "NOT_FOUND") << path;
  }
  // The query string is decoded, the path is not.
  EXPECT_EQ(Exchange(port(), Get("/v1/jobs?state=succ%65eded", client_token_)).status, 200);
  EXPECT_EQ(Exchange(port(), Get("/v1/jobs?state=nope", client_token_)).status, 400);
}

}  // namespace
}  // namespace rgbd::server::testing

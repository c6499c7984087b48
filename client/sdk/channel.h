// Connecting to an rgbd-server: the channel factory and the per-call context shared by the client
// commands and the worker (both are clients of the server's gRPC API, proto/rgbd/v1/rgbd.proto).
//
// Authentication is the metadata `authorization: Bearer <token>` on every call (added per call,
// so it works over plain-text loopback channels too, where gRPC would drop call credentials).
// TLS is used when a CA file is given (the server's --tls-cert is then checked against it).
#pragma once

#include <chrono>
#include <memory>
#include <string>

#include <grpcpp/grpcpp.h>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace rgbd::client {

struct ChannelOptions {
  std::string server;       // HOST:PORT of the server's gRPC endpoint, e.g. "127.0.0.1:50051"
  std::string token;        // bearer token (`rgbd-server token create`); empty sends none
  std::string tls_ca_file;  // PEM CA certificate; non-empty switches the channel to TLS
  // Largest message the channel accepts, bytes (frames and artifact chunks stay far below).
  int max_message_bytes = 64 << 20;

  bool Check(std::string* why) const;
};

// A connection to the server: the channel plus what every call needs (the token).
class Connection {
 public:
  static absl::StatusOr<Connection> Open(const ChannelOptions& options);

  const std::shared_ptr<grpc::Channel>& channel() const { return channel_; }
  const ChannelOptions& options() const { return options_; }

  // A new context for one call carrying the bearer token; `timeout` <= 0 means no deadline.
  std::unique_ptr<grpc::ClientContext> NewContext(std::chrono::milliseconds timeout) const;

 private:
  ChannelOptions options_;
  std::shared_ptr<grpc::Channel> channel_;
};

// Converts a gRPC status to the absl status of the same code and message.
absl::Status FromGrpc(const grpc::Status& status);
// Converts a google.rpc code (as carried in FrameAck.code) to absl.
absl::Status FromRpcCode(int code, const std::string& message);
// True for the codes worth retrying after a backoff (UNAVAILABLE, DEADLINE_EXCEEDED, ABORTED,
// RESOURCE_EXHAUSTED, INTERNAL from a torn-down stream, UNKNOWN from a dropped connection).
bool IsTransient(const absl::Status& status);

// Exponential backoff with a cap: Next() returns initial, 2*initial, ... up to max.
class Backoff {
 public:
  Backoff(std::chrono::milliseconds initial, std::chrono::milliseconds max) : next_(initial), max_(max) {}
  std::chrono::milliseconds Next();

 private:
  std::chrono::milliseconds next_;
  std::chrono::milliseconds max_;
};

}  // namespace rgbd::client

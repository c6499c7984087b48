#include "client/sdk/channel.h"

#include <fstream>
#include <sstream>

namespace rgbd::client {

bool ChannelOptions::Check(std::string* why) const {
  if (server.empty()) {
    *why = "no server given (--server HOST:PORT or RGBD_SERVER)";
    return false;
  }
  if (server.find(':') == std::string::npos) {
    *why = "server '" + server + "' is not HOST:PORT";
    return false;
  }
  if (max_message_bytes < (1 << 20)) {
    *why = "max_message_bytes must be at least 1 MiB";
    return false;
  }
  return true;
}

absl::StatusOr<Connection> Connection::Open(const ChannelOptions& options) {
  std::string why;
  if (!options.Check(&why)) return absl::InvalidArgumentError(why);
  std::shared_ptr<grpc::ChannelCredentials> credentials;
  if (options.tls_ca_file.empty()) {
    credentials = grpc::InsecureChannelCredentials();
  } else {
    std::ifstream in(options.tls_ca_file, std::ios::binary);
    if (!in) return absl::NotFoundError("cannot read the CA file " + options.tls_ca_file);
    std::ostringstream pem;
    pem << in.rdbuf();
    grpc::SslCredentialsOptions ssl;
    ssl.pem_root_certs = pem.str();
    credentials = grpc::SslCredentials(ssl);
  }
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(options.max_message_bytes);
  args.SetMaxSendMessageSize(options.max_message_bytes);
  // Reconnect quickly after a server restart (the default backoff grows to two minutes).
  args.SetInt(GRPC_ARG_MAX_RECONNECT_BACKOFF_MS, 2000);
  args.SetInt(GRPC_ARG_INITIAL_RECONNECT_BACKOFF_MS, 200);
  args.SetInt(GRPC_ARG_MIN_RECONNECT_BACKOFF_MS, 200);
  Connection connection;
  connection.options_ = options;
  connection.channel_ = grpc::CreateCustomChannel(options.server, credentials, args);
  return connection;
}

std::unique_ptr<grpc::ClientContext> Connection::NewContext(std::chrono::milliseconds timeout) const {
  auto context = std::make_unique<grpc::ClientContext>();
  if (!options_.token.empty()) context->AddMetadata("authorization", "Bearer " + options_.token);
  if (timeout.count() > 0) context->set_deadline(std::chrono::system_clock::now() + timeout);
  return context;
}

absl::Status FromGrpc(const grpc::Status& status) {
  if (status.ok()) return absl::OkStatus();
  return absl::Status(static_cast<absl::StatusCode>(status.error_code()), status.error_message());
}

absl::Status FromRpcCode(int code, const std::string& message) {
  if (code == 0) return absl::UnknownError(message.empty() ? "rejected" : message);
  return absl::Status(static_cast<absl::StatusCode>(code), message);
}

bool IsTransient(const absl::Status& status) {
  switch (status.code()) {
    case absl::StatusCode::kUnavailable:
    case absl::StatusCode::kDeadlineExceeded:
    case absl::StatusCode::kAborted:
    case absl::StatusCode::kResourceExhausted:
    case absl::StatusCode::kUnknown:
      return true;
    case absl::StatusCode::kInternal:
      // gRPC reports a stream torn down by a dying peer as INTERNAL ("RST_STREAM" etc.).
      return status.message().find("RST_STREAM") != absl::string_view::npos ||
             status.message().find("Stream removed") != absl::string_view::npos ||
             status.message().find("Socket closed") != absl::string_view::npos;
    default:
      return false;
  }
}

std::chrono::milliseconds Backoff::Next() {
  const std::chrono::milliseconds current = next_;
  next_ = std::min(max_, next_ * 2);
  return current;
}

}  // namespace rgbd::client

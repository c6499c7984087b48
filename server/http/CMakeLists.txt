# The HTTP gateway's transport: an asynchronous HTTP/1.1 server with deadlines and connection
# caps (Boost.Beast + Asio, OpenSSL for TLS) with its route table, and RFC 9110 byte ranges as
# a library of their own (pure functions; unit test and fuzzer: server/fuzz/byte_ranges_fuzzer.cc).
find_package(OpenSSL REQUIRED)
rgbd_library(rgbd_http_ranges SOURCES byte_ranges.cc DEPS absl::strings)
rgbd_test(byte_ranges_test SOURCES byte_ranges_test.cc DEPS rgbd_http_ranges absl::strings)
rgbd_library(rgbd_http_server
  SOURCES http_server.cc
  DEPS rgbd_http_ranges Boost::headers OpenSSL::SSL OpenSSL::Crypto Threads::Threads
       nlohmann_json::nlohmann_json spdlog::spdlog absl::status absl::statusor absl::strings)

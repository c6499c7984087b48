# The server's API edge: gRPC services, HTTP gateway, frame ingest, worker processes and the app
# that wires them (rgbd_server_app, linked by server/main.cc). Never links OpenCV/PCL/Ceres.
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
find_package(OpenSSL REQUIRED)
rgbd_library(rgbd_server_app
  SOURCES convert.cc ingest.cc services.cc http_gateway.cc worker_pool.cc server_app.cc
  DEPS rgbd_server_store rgbd_server_queue rgbd_server_auth rgbd_codec rgbd_proto
       PkgConfig::HTTPLIB OpenSSL::SSL OpenSSL::Crypto PkgConfig::XXHASH
       nlohmann_json::nlohmann_json spdlog::spdlog gRPC::grpc++ absl::strings absl::str_format)
if(RGBD_BUILD_BENCHMARKS AND RGBD_BUILD_TESTS)
  rgbd_benchmark(ingest_benchmark SOURCES ingest_benchmark.cc
    DEPS rgbd_server_app rgbd_codec_cv rgbd_dataset GTest::gtest benchmark::benchmark_main)
endif()

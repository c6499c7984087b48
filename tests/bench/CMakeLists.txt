# Benchmarks (not tests): Google Benchmark binaries in build/bench/.
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
if(RGBD_BUILD_BENCHMARKS AND RGBD_BUILD_TESTS AND TARGET rgbd_server_app)
  # Issue 4: dispatch overhead per job through 4 workers, status latency with 64 pollers.
  rgbd_benchmark(jobs_benchmark SOURCES jobs_benchmark.cc
    DEPS rgbd_server_app rgbd_codec_cv rgbd_dataset rgbd_proto PkgConfig::HTTPLIB GTest::gtest benchmark::benchmark_main)
endif()

# Benchmarks (not tests): Google Benchmark binaries in build/bench/.
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
if(RGBD_BUILD_BENCHMARKS AND RGBD_BUILD_TESTS AND TARGET rgbd_server_app)
  # Issue 4: dispatch overhead per job through 4 workers, status latency with 64 pollers.
  rgbd_benchmark(jobs_benchmark SOURCES jobs_benchmark.cc
    DEPS rgbd_server_app rgbd_codec_cv rgbd_dataset rgbd_proto PkgConfig::HTTPLIB GTest::gtest benchmark::benchmark_main)
  # Issue 11: 32 clients uploading and polling for 60 s against the rgbd-server binary.
  rgbd_benchmark(load_benchmark SOURCES load_benchmark.cc
    DEPS rgbd_server_app rgbd_codec_cv rgbd_dataset rgbd_proto GTest::gtest benchmark::benchmark_main)
  if(TARGET load_benchmark AND TARGET rgbd-server)
    add_dependencies(load_benchmark rgbd-server)
  endif()
endif()

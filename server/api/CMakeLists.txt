# The server's API edge: gRPC services, HTTP gateway, frame ingest, worker processes and the app
# that wires them (rgbd_server_app, linked by server/main.cc). Never links OpenCV/PCL/Ceres.
# The tests use cpp-httplib as their HTTP client; the gateway serves with server/http.
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
# The viewer's page, script and the pinned three.js files, embedded at configure time (viewer.h).
set(RGBD_VIEWER_ASSETS_CC ${CMAKE_CURRENT_BINARY_DIR}/viewer_assets.cc)
find_package(Python3 REQUIRED COMPONENTS Interpreter)
execute_process(
  COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/viewer/embed_assets.py
          --out ${RGBD_VIEWER_ASSETS_CC} --cache-dir ${CMAKE_BINARY_DIR}/_deps/npm
          --page ${CMAKE_CURRENT_SOURCE_DIR}/viewer/viewer.html
          --script ${CMAKE_CURRENT_SOURCE_DIR}/viewer/viewer.js
  RESULT_VARIABLE rgbd_viewer_embed_result)
if(NOT rgbd_viewer_embed_result EQUAL 0)
  message(FATAL_ERROR "server/api/viewer/embed_assets.py failed")
endif()
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS
  viewer/embed_assets.py viewer/viewer.html viewer/viewer.js)
rgbd_library(rgbd_server_app
  SOURCES convert.cc ingest.cc services.cc lifecycle.cc http_gateway.cc worker_pool.cc server_app.cc
          metrics.cc viewer.cc call_policy.cc ${RGBD_VIEWER_ASSETS_CC}
  DEPS rgbd_server_store rgbd_server_queue rgbd_server_auth rgbd_codec rgbd_proto rgbd_calibration_check
       rgbd_http_server PkgConfig::XXHASH
       nlohmann_json::nlohmann_json spdlog::spdlog gRPC::grpc++ gRPC::grpc++_reflection
       absl::strings absl::str_format)
if(RGBD_BUILD_BENCHMARKS AND RGBD_BUILD_TESTS)
  rgbd_benchmark(ingest_benchmark SOURCES ingest_benchmark.cc
    DEPS rgbd_server_app rgbd_codec_cv rgbd_dataset GTest::gtest benchmark::benchmark_main)
endif()
rgbd_test(metrics_test SOURCES metrics_test.cc DEPS rgbd_server_app PkgConfig::HTTPLIB GTest::gmock)
rgbd_test(convert_test SOURCES convert_test.cc DEPS rgbd_server_app)
rgbd_test(ingest_test SOURCES ingest_test.cc DEPS rgbd_server_app)
rgbd_test(viewer_test SOURCES viewer_test.cc DEPS rgbd_server_app PkgConfig::HTTPLIB)
# The viewer in headless Chromium (viewer/browser_test.py: a real job, then playwright-core from
# npm drives /usr/bin/chromium; deploy/install-deps.sh installs chromium).
if(RGBD_BUILD_TESTS AND TARGET rgbd-worker)
  add_test(NAME server/api/viewer_browser_test
           COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/viewer/browser_test.py
           WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
  set_tests_properties(server/api/viewer_browser_test PROPERTIES TIMEOUT 900
    LABELS "integration;browser"
    ENVIRONMENT "RGBD_SOURCE_DIR=${PROJECT_SOURCE_DIR};RGBD_BINARY_DIR=${CMAKE_BINARY_DIR}")
endif()

cmake_minimum_required(VERSION 3.25)
# C is needed by PCL/VTK's and gRPC's find modules on Debian 12.
project(rgbd_recon VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

option(RGBD_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(RGBD_BUILD_TESTS "Build the unit and integration tests" ON)
option(RGBD_BUILD_BENCHMARKS "Build the Google Benchmarks" ON)

include(cmake/rgbd.cmake)

# Dependencies: all from Debian 12's archive (deploy/install-deps.sh).
find_package(Threads REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(absl REQUIRED)
find_package(Protobuf REQUIRED)
find_package(gRPC CONFIG REQUIRED)
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs features2d calib3d flann)
find_package(Ceres REQUIRED)
find_package(SQLite3 REQUIRED)
find_package(draco REQUIRED)
find_package(CLI11 CONFIG REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(spdlog REQUIRED)
# The HTTP gateway's server (server/http): Boost.Beast and Asio, header-only.
find_package(Boost 1.74 REQUIRED)
# cpp-httplib (the tests' HTTP client) ships only a pkg-config file on Debian 12: pkg_check_modules.
find_package(PkgConfig REQUIRED)
pkg_check_modules(ZSTD REQUIRED IMPORTED_TARGET libzstd)
pkg_check_modules(XXHASH REQUIRED IMPORTED_TARGET libxxhash)
if(RGBD_BUILD_TESTS)
  find_package(GTest REQUIRED)
  enable_testing()
endif()
if(RGBD_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED)
endif()

# Layering, bottom to top (docs/architecture.md):
#   common (util, geometry, dataset, eval, codec) -> proto
#   -> worker pipeline modules -> worker runner / server / client
add_subdirectory(common)
add_subdirectory(proto)
add_subdirectory(tests/testing)
add_subdirectory(worker)
add_subdirectory(server)
add_subdirectory(client)
add_subdirectory(tests)

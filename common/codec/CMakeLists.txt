# The frame codec: rgbd_codec (no OpenCV; the server links it) and rgbd_codec_cv (cv::Mat helpers).
find_package(PNG REQUIRED)
find_package(JPEG REQUIRED)

rgbd_library(rgbd_codec
  SOURCES frame_codec.cc rvl.cc zstd_delta.cc png_io.cc jpeg_io.cc
  DEPS absl::status absl::statusor absl::strings PkgConfig::ZSTD PkgConfig::XXHASH PNG::PNG
       JPEG::JPEG)
rgbd_library(rgbd_codec_cv SOURCES frame_codec_cv.cc DEPS rgbd_codec opencv_core opencv_imgcodecs)

rgbd_test(frame_codec_test SOURCES frame_codec_test.cc codec_test_data.cc
  DEPS rgbd_codec opencv_core opencv_imgcodecs opencv_imgproc ZLIB::ZLIB PkgConfig::ZSTD)
rgbd_test(frame_codec_robustness_test SOURCES frame_codec_robustness_test.cc codec_test_data.cc
  DEPS rgbd_codec opencv_core opencv_imgcodecs)
rgbd_test(frame_codec_cv_test SOURCES frame_codec_cv_test.cc codec_test_data.cc
  DEPS rgbd_codec_cv opencv_core opencv_imgcodecs)

rgbd_benchmark(codec_benchmark SOURCES codec_benchmark.cc codec_test_data.cc
  DEPS rgbd_codec_cv opencv_core opencv_imgcodecs)

# libFuzzer targets, only with clang: cmake -DCMAKE_CXX_COMPILER=clang++ -DRGBD_BUILD_FUZZERS=ON
option(RGBD_BUILD_FUZZERS "Build the libFuzzer targets (clang only)" OFF)
if(RGBD_BUILD_FUZZERS AND CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  target_compile_options(rgbd_codec PRIVATE -fsanitize=fuzzer-no-link,address,undefined)
  target_link_options(rgbd_codec PUBLIC -fsanitize=address,undefined)
  add_subdirectory(fuzz)
endif()

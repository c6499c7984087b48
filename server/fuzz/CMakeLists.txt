# libFuzzer targets of the service (issue 11), clang only:
#   cmake -S . -B build-fuzz -G Ninja -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_C_COMPILER=clang \
#     -DCMAKE_BUILD_TYPE=RelWithDebInfo -DRGBD_BUILD_FUZZERS=ON \
#     -DCMAKE_CXX_FLAGS="-fsanitize=fuzzer-no-link,address,undefined" -DRGBD_TOLERATE_MISSING=ON
#   ninja -C build-fuzz proto_request_fuzzer http_request_fuzzer calibration_fuzzer dataset_lists_fuzzer \
#     dataset_layouts_fuzzer color_decode_fuzzer codec_fuzzer byte_ranges_fuzzer
#   server/fuzz/run_fuzzers.sh build-fuzz 60      # each fuzzer 60 s on its committed corpus
# The libraries get coverage instrumentation from CMAKE_CXX_FLAGS; the targets add the driver.
function(rgbd_fuzzer name)
  cmake_parse_arguments(ARG "" "" "SOURCES;DEPS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/fuzz)
  target_compile_options(${name} PRIVATE ${RGBD_WARNINGS} -fsanitize=fuzzer,address,undefined)
  target_link_options(${name} PRIVATE -fsanitize=fuzzer,address,undefined)
  target_link_libraries(${name} PRIVATE ${ARG_DEPS})
endfunction()
rgbd_fuzzer(proto_request_fuzzer SOURCES proto_request_fuzzer.cc DEPS rgbd_server_app rgbd_codec_cv)
rgbd_fuzzer(http_request_fuzzer SOURCES http_request_fuzzer.cc DEPS rgbd_server_app rgbd_codec_cv)
# The gateway's Range parser alone (server/http/byte_ranges.h), with its invariants.
rgbd_fuzzer(byte_ranges_fuzzer SOURCES byte_ranges_fuzzer.cc DEPS rgbd_http_ranges)
if(TARGET rgbd_dataset)
  rgbd_fuzzer(calibration_fuzzer SOURCES calibration_fuzzer.cc DEPS rgbd_dataset)
  rgbd_fuzzer(dataset_lists_fuzzer SOURCES dataset_lists_fuzzer.cc DEPS rgbd_dataset)
  # The Redwood and 7-Scenes readers (intrinsics, pose files); the source lives by the parser.
  rgbd_fuzzer(dataset_layouts_fuzzer
    SOURCES ${PROJECT_SOURCE_DIR}/common/dataset/fuzz/dataset_layouts_fuzzer.cc DEPS rgbd_dataset)
endif()

# libFuzzer targets (clang only; see common/codec/CMakeLists.txt, RGBD_BUILD_FUZZERS).
add_executable(codec_fuzzer depth_decode_fuzzer.cc)
target_compile_options(codec_fuzzer PRIVATE -fsanitize=fuzzer,address,undefined)
target_link_options(codec_fuzzer PRIVATE -fsanitize=fuzzer,address,undefined)
target_link_libraries(codec_fuzzer PRIVATE rgbd_codec)

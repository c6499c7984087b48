# libFuzzer targets (clang only; see common/codec/CMakeLists.txt, RGBD_BUILD_FUZZERS), run by
# server/fuzz/run_fuzzers.sh. codec_fuzzer's seed corpus (corpus/codec) is its own 60 s run from
# nothing, minimised with -merge=1.
add_executable(codec_fuzzer depth_decode_fuzzer.cc)
set_target_properties(codec_fuzzer PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/fuzz)
target_compile_options(codec_fuzzer PRIVATE -fsanitize=fuzzer,address,undefined)
target_link_options(codec_fuzzer PRIVATE -fsanitize=fuzzer,address,undefined)
target_link_libraries(codec_fuzzer PRIVATE rgbd_codec)
# The colour checks of every uploaded frame (ValidateColor) and the decoder, from real small
# JPEG/PNG seeds (corpus/color_decode); run by server/fuzz/run_fuzzers.sh.
add_executable(color_decode_fuzzer color_decode_fuzzer.cc)
set_target_properties(color_decode_fuzzer PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/fuzz)
target_compile_options(color_decode_fuzzer PRIVATE ${RGBD_WARNINGS} -fsanitize=fuzzer,address,undefined)
target_link_options(color_decode_fuzzer PRIVATE -fsanitize=fuzzer,address,undefined)
target_link_libraries(color_decode_fuzzer PRIVATE rgbd_codec)

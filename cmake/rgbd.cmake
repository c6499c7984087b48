# Project-wide helpers: warnings, sanitizers, and one-line library/test/benchmark registration.

set(RGBD_WARNINGS -Wall -Wextra -Wno-unused-parameter)
# GCC 12 reports a false -Wrestrict inside std::string's inlined copies at -O2/-O3 (GCC bug 105329).
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13)
  list(APPEND RGBD_WARNINGS -Wno-restrict)
endif()
if(RGBD_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
  # -O1 in the sanitizer build, as AddressSanitizer's documentation advises: at -O0 the Eigen-heavy
  # tests ran 5-16x slower than at -O1 and CI's sanitizer stage took 35 minutes (docs/operations.md,
  # "CI"). -O1 keeps the assertions (no NDEBUG) and every check. -g1 (line tables, what the
  # sanitizers' stack traces print: function, file and line) instead of full debug information:
  # the build was 25 of the stage's 31 minutes.
  add_compile_options($<$<CONFIG:Debug>:-O1> $<$<CONFIG:Debug>:-g1>)
endif()
# Under AddressSanitizer Eigen stops trusting malloc's 16-byte alignment (Memory.h tests
# __SANITIZE_ADDRESS__) and switches to its offset "handmade" allocator, while Debian's libceres was
# built without it and frees the same header-instantiated matrices with plain free(): ASan reports a
# bad-free inside ceres::Covariance. glibc's and ASan's malloc both return 16-byte aligned blocks on
# x86-64 (Eigen asserts it in Debug), so the build says so and both sides agree again.
if(RGBD_SANITIZE OR CMAKE_CXX_FLAGS MATCHES "sanitize=[a-z,-]*address")
  add_compile_definitions(EIGEN_MALLOC_ALREADY_ALIGNED=1)
endif()

# For engineers building while others edit the same tree: with RGBD_TOLERATE_MISSING=ON a library
# or test whose sources are not all present yet is skipped with a warning. Off by default (and in CI).
option(RGBD_TOLERATE_MISSING "Skip targets whose sources do not exist yet (development only)" OFF)
function(rgbd_sources_exist out)
  set(${out} TRUE PARENT_SCOPE)
  if(NOT RGBD_TOLERATE_MISSING)
    return()
  endif()
  foreach(source IN LISTS ARGN)
    if(NOT IS_ABSOLUTE ${source})
      set(source ${CMAKE_CURRENT_SOURCE_DIR}/${source})
    endif()
    if(NOT EXISTS ${source})
      message(WARNING "skipping a target: ${source} does not exist yet")
      set(${out} FALSE PARENT_SCOPE)
      return()
    endif()
  endforeach()
endfunction()

# rgbd_library(NAME SOURCES ... DEPS ...): a module library; headers are included by their path from
# the repository root, e.g. #include "common/geometry/rigid3.h".
function(rgbd_library name)
  cmake_parse_arguments(ARG "" "" "SOURCES;DEPS" ${ARGN})
  rgbd_sources_exist(present ${ARG_SOURCES})
  if(NOT present)
    return()
  endif()
  add_library(${name} STATIC ${ARG_SOURCES})
  target_include_directories(${name} PUBLIC ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR})
  target_compile_options(${name} PRIVATE ${RGBD_WARNINGS})
  target_link_libraries(${name} PUBLIC ${ARG_DEPS})
endfunction()

# rgbd_test(NAME SOURCES ... DEPS ... [LABELS ...]): a GoogleTest binary registered with ctest as
# <module>/<name>, run from the repository root so tests can find ../shared/data.
function(rgbd_test name)
  if(NOT RGBD_BUILD_TESTS)
    return()
  endif()
  cmake_parse_arguments(ARG "" "TIMEOUT" "SOURCES;DEPS;LABELS" ${ARGN})
  rgbd_sources_exist(present ${ARG_SOURCES})
  if(NOT present)
    return()
  endif()
  add_executable(${name} ${ARG_SOURCES})
  set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
  target_compile_options(${name} PRIVATE ${RGBD_WARNINGS})
  target_link_libraries(${name} PRIVATE ${ARG_DEPS} GTest::gtest GTest::gmock GTest::gtest_main)
  file(RELATIVE_PATH rel ${PROJECT_SOURCE_DIR} ${CMAKE_CURRENT_SOURCE_DIR})
  add_test(NAME ${rel}/${name} COMMAND ${name} WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
  if(NOT ARG_TIMEOUT)
    set(ARG_TIMEOUT 300)
  endif()
  set_tests_properties(${rel}/${name} PROPERTIES TIMEOUT ${ARG_TIMEOUT}
    ENVIRONMENT "RGBD_SOURCE_DIR=${PROJECT_SOURCE_DIR};RGBD_BINARY_DIR=${CMAKE_BINARY_DIR}")
  if(ARG_LABELS)
    set_tests_properties(${rel}/${name} PROPERTIES LABELS "${ARG_LABELS}")
  endif()
endfunction()

# rgbd_benchmark(NAME SOURCES ... DEPS ...): a Google Benchmark binary in build/bench/ (not a test).
function(rgbd_benchmark name)
  if(NOT RGBD_BUILD_BENCHMARKS)
    return()
  endif()
  cmake_parse_arguments(ARG "" "" "SOURCES;DEPS" ${ARGN})
  rgbd_sources_exist(present ${ARG_SOURCES})
  if(NOT present)
    return()
  endif()
  add_executable(${name} ${ARG_SOURCES})
  set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bench)
  target_compile_options(${name} PRIVATE ${RGBD_WARNINGS})
  target_link_libraries(${name} PRIVATE ${ARG_DEPS} benchmark::benchmark)
endfunction()

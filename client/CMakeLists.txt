if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/sdk/CMakeLists.txt)
  add_subdirectory(sdk)
endif()
add_subdirectory(cli)

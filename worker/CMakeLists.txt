# The pipeline modules, bottom to top (docs/architecture.md). Each folder is one library with its
# tests beside it; a folder is added once it has a CMakeLists.txt.
foreach(module IN ITEMS depth estimators odometry fusion meshing export evaluation calibration features sfm optimization
                        registration dense pipeline runner)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${module}/CMakeLists.txt)
    add_subdirectory(${module})
  endif()
endforeach()
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/main.cc)
  add_executable(rgbd-worker main.cc)
  target_compile_options(rgbd-worker PRIVATE ${RGBD_WARNINGS})
  target_link_libraries(rgbd-worker PRIVATE rgbd_runner)
endif()

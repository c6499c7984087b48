find_package(OpenMP REQUIRED)
rgbd_library(rgbd_odometry SOURCES icp.cc depth_odometry.cc
  DEPS rgbd_depth rgbd_geometry rgbd_estimators opencv_features2d OpenMP::OpenMP_CXX absl::status absl::statusor
       absl::strings)
rgbd_test(icp_test SOURCES icp_test.cc DEPS rgbd_odometry rgbd_testing)
rgbd_test(depth_odometry_test SOURCES depth_odometry_test.cc DEPS rgbd_odometry rgbd_testing)
rgbd_benchmark(icp_benchmark SOURCES icp_benchmark.cc DEPS rgbd_odometry rgbd_dataset)

# Offline evaluation tool (not a test): runs the odometry over a dataset and writes a TUM trajectory.
add_executable(odometry_tool odometry_tool.cc)
set_target_properties(odometry_tool PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bench)
target_compile_options(odometry_tool PRIVATE ${RGBD_WARNINGS})
target_link_libraries(odometry_tool PRIVATE rgbd_odometry rgbd_dataset)
# worker/fusion is added after this folder; link it (frame-to-model mode) once it exists.
function(rgbd_odometry_tool_link_fusion)
  if(TARGET rgbd_fusion)
    target_link_libraries(odometry_tool PRIVATE rgbd_fusion opencv_calib3d opencv_imgproc)
    target_compile_definitions(odometry_tool PRIVATE RGBD_ODOMETRY_TOOL_WITH_FUSION=1)
  endif()
endfunction()
cmake_language(DEFER DIRECTORY ${CMAKE_SOURCE_DIR} CALL rgbd_odometry_tool_link_fusion)

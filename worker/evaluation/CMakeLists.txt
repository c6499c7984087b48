# The enhanced model against the depth the job did not use (range_evaluation.h; `rgbd eval --mesh`),
# and the depth images' agreement under a trajectory (depth_consistency.h; the refinement's gate).
rgbd_library(rgbd_evaluation SOURCES range_evaluation.cc depth_consistency.cc
  DEPS rgbd_export rgbd_meshing rgbd_dataset nlohmann_json::nlohmann_json opencv_calib3d opencv_imgproc
       absl::status absl::statusor absl::strings absl::str_format)
if(TARGET rgbd_testing)
  rgbd_test(range_evaluation_test SOURCES range_evaluation_test.cc DEPS rgbd_evaluation rgbd_testing)
  rgbd_test(depth_consistency_test SOURCES depth_consistency_test.cc DEPS rgbd_evaluation rgbd_testing)
endif()
# Measurement program (build/bench/depth_consistency_tool): the gate's score of given trajectories.
add_executable(depth_consistency_tool depth_consistency_tool.cc)
target_link_libraries(depth_consistency_tool PRIVATE rgbd_evaluation rgbd_depth rgbd_dataset)
set_target_properties(depth_consistency_tool PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bench)

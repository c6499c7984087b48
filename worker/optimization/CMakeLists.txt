# Joint optimization of the depth poses and loop closure (paper §3.4.2, eq. 11-13; docs/optimization.md).
rgbd_library(rgbd_optimization SOURCES joint_optimization.cc loop_closure.cc depth_refinement.cc front_end_cache.cc
  DEPS rgbd_features rgbd_estimators rgbd_geometry rgbd_dataset Ceres::ceres Eigen3::Eigen opencv_core
       nlohmann_json::nlohmann_json absl::status absl::statusor absl::strings absl::str_format)
rgbd_test(joint_optimization_test SOURCES joint_optimization_test.cc DEPS rgbd_optimization)
rgbd_test(loop_closure_test SOURCES loop_closure_test.cc DEPS rgbd_optimization)
rgbd_test(depth_refinement_test SOURCES depth_refinement_test.cc DEPS rgbd_optimization)
rgbd_test(cost_functions_test SOURCES cost_functions_test.cc DEPS rgbd_optimization)
rgbd_benchmark(joint_optimization_benchmark SOURCES joint_optimization_benchmark.cc DEPS rgbd_optimization)
rgbd_benchmark(depth_refinement_benchmark SOURCES depth_refinement_benchmark.cc DEPS rgbd_optimization)

# Offline measurement tools (not tests): ICP poses + RGB front end + loop closure + joint optimization
# (optimization_tool) or the joint RGB-D refinement (refine_tool) over a dataset, writing the
# optimized TUM trajectory.
if(TARGET rgbd_optimization)
  add_executable(optimization_tool optimization_tool.cc)
  set_target_properties(optimization_tool PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bench)
  target_compile_options(optimization_tool PRIVATE ${RGBD_WARNINGS})
  target_link_libraries(optimization_tool PRIVATE rgbd_optimization rgbd_dataset)
  add_executable(refine_tool refine_tool.cc)
  set_target_properties(refine_tool PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bench)
  target_compile_options(refine_tool PRIVATE ${RGBD_WARNINGS})
  target_link_libraries(refine_tool PRIVATE rgbd_optimization rgbd_dataset rgbd_eval rgbd_util)
endif()

# Joint optimization of the depth poses and loop closure (paper §3.4.2, eq. 11-13; docs/optimization.md).
rgbd_library(rgbd_optimization SOURCES joint_optimization.cc loop_closure.cc
  DEPS rgbd_features rgbd_estimators rgbd_geometry Ceres::ceres Eigen3::Eigen opencv_core
       absl::status absl::statusor absl::strings absl::str_format)
rgbd_test(joint_optimization_test SOURCES joint_optimization_test.cc DEPS rgbd_optimization)
rgbd_test(loop_closure_test SOURCES loop_closure_test.cc DEPS rgbd_optimization)
rgbd_benchmark(joint_optimization_benchmark SOURCES joint_optimization_benchmark.cc DEPS rgbd_optimization)

# Offline measurement tool (not a test): ICP poses + RGB front end + loop closure + joint optimization
# over a dataset, writing the optimized TUM trajectory.
if(TARGET rgbd_optimization)
  add_executable(optimization_tool optimization_tool.cc)
  set_target_properties(optimization_tool PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bench)
  target_compile_options(optimization_tool PRIVATE ${RGBD_WARNINGS})
  target_link_libraries(optimization_tool PRIVATE rgbd_optimization rgbd_dataset)
endif()

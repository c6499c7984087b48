# The enhanced model (paper §3.4.4): plane-sweep dense matching of the registered colour key frames
# and its fusion with the depth model.
rgbd_library(rgbd_dense SOURCES plane_sweep.cc pose_refinement.cc dense_enhancement.cc
  DEPS rgbd_geometry rgbd_fusion rgbd_meshing rgbd_util opencv_core opencv_imgproc opencv_calib3d
       absl::status absl::statusor absl::strings Threads::Threads)
if(TARGET rgbd_testing)
  rgbd_test(plane_sweep_test SOURCES plane_sweep_test.cc DEPS rgbd_dense rgbd_testing)
  rgbd_test(pose_refinement_test SOURCES pose_refinement_test.cc DEPS rgbd_dense rgbd_testing)
  rgbd_test(dense_enhancement_test SOURCES dense_enhancement_test.cc DEPS rgbd_dense rgbd_testing rgbd_export)
endif()
add_executable(dense_tool dense_tool.cc)
target_compile_options(dense_tool PRIVATE ${RGBD_WARNINGS})
target_link_libraries(dense_tool PRIVATE rgbd_dense rgbd_dataset rgbd_export CLI11::CLI11 nlohmann_json::nlohmann_json)
if(TARGET rgbd_testing)
  rgbd_benchmark(dense_benchmark SOURCES dense_benchmark.cc DEPS rgbd_dense rgbd_testing)
endif()

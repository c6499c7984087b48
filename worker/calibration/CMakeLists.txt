# Camera and rig calibration (paper §3.2, eq. 1-7, Table 2) and the depth-to-colour pixel
# correction (§3.3.1). docs/calibration.md.
rgbd_library(rgbd_calibration
  SOURCES checkerboard.cc homography.cc zhang_initialization.cc camera_calibration.cc affine_correction.cc
          edge_alignment.cc
  DEPS rgbd_geometry rgbd_util Ceres::ceres Eigen3::Eigen opencv_core opencv_imgproc opencv_imgcodecs opencv_calib3d
       absl::status absl::statusor absl::strings absl::str_format
       nlohmann_json::nlohmann_json)
rgbd_test(homography_test SOURCES homography_test.cc DEPS rgbd_calibration)
rgbd_test(zhang_initialization_test SOURCES zhang_initialization_test.cc DEPS rgbd_calibration)
rgbd_test(checkerboard_test SOURCES checkerboard_test.cc DEPS rgbd_calibration opencv_imgcodecs)
rgbd_test(camera_calibration_test SOURCES camera_calibration_test.cc
  DEPS rgbd_calibration opencv_imgcodecs opencv_calib3d TIMEOUT 120)
rgbd_test(affine_correction_test SOURCES affine_correction_test.cc DEPS rgbd_calibration)
rgbd_test(calibration_file_test SOURCES calibration_file_test.cc DEPS rgbd_calibration rgbd_dataset)
rgbd_test(rendered_board_test SOURCES rendered_board_test.cc DEPS rgbd_calibration TIMEOUT 120)
rgbd_benchmark(calibration_benchmark SOURCES calibration_benchmark.cc DEPS rgbd_calibration)
rgbd_test(edge_alignment_test SOURCES edge_alignment_test.cc DEPS rgbd_calibration rgbd_dataset)
add_executable(edge_calibration_tool edge_calibration_tool.cc)
target_link_libraries(edge_calibration_tool PRIVATE rgbd_calibration rgbd_dataset)
set_target_properties(edge_calibration_tool PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bench)

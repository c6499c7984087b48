# The enhanced model against the depth the job did not use (range_evaluation.h; `rgbd eval --mesh`).
rgbd_library(rgbd_evaluation SOURCES range_evaluation.cc
  DEPS rgbd_export rgbd_meshing rgbd_dataset nlohmann_json::nlohmann_json opencv_calib3d opencv_imgproc
       absl::status absl::statusor absl::strings absl::str_format)
if(TARGET rgbd_testing)
  rgbd_test(range_evaluation_test SOURCES range_evaluation_test.cc DEPS rgbd_evaluation rgbd_testing)
endif()

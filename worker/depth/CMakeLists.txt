rgbd_library(rgbd_depth SOURCES depth_preprocessing.cc
  DEPS rgbd_geometry opencv_core opencv_imgproc absl::status absl::statusor absl::strings)
rgbd_test(depth_preprocessing_test SOURCES depth_preprocessing_test.cc DEPS rgbd_depth)

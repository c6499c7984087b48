rgbd_library(rgbd_depth SOURCES depth_preprocessing.cc depth_registration.cc
  DEPS rgbd_geometry opencv_core opencv_imgproc absl::status absl::statusor absl::strings)
rgbd_test(depth_preprocessing_test SOURCES depth_preprocessing_test.cc DEPS rgbd_depth)
if(TARGET rgbd_testing)
  rgbd_test(depth_registration_test SOURCES depth_registration_test.cc DEPS rgbd_depth rgbd_testing rgbd_dataset)
endif()

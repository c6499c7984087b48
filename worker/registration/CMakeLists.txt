# Registration of the RGB model into the depth model: Algorithms 2-3, eq. 14-19 (docs/registration.md).
rgbd_library(rgbd_registration SOURCES registration.cc
  DEPS rgbd_estimators rgbd_geometry Ceres::ceres Eigen3::Eigen absl::status absl::statusor absl::strings absl::str_format)
rgbd_test(registration_test SOURCES registration_test.cc DEPS rgbd_registration)
rgbd_benchmark(registration_benchmark SOURCES registration_benchmark.cc DEPS rgbd_registration)

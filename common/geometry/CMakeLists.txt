rgbd_library(rgbd_geometry SOURCES camera.cc rigid3.cc DEPS Eigen3::Eigen)
# OpenCV only as the reference model of the distortion test.
rgbd_test(camera_test SOURCES camera_test.cc DEPS rgbd_geometry opencv_core opencv_calib3d)
rgbd_test(rigid3_test SOURCES rigid3_test.cc DEPS rgbd_geometry)
# The checks of a sensor calibration (calibration_check.h), a library of its own so that the
# server links them without the rest of the geometry's users relinking when they change.
rgbd_library(rgbd_calibration_check SOURCES calibration_check.cc DEPS rgbd_geometry absl::status absl::strings)
rgbd_test(calibration_check_test SOURCES calibration_check_test.cc DEPS rgbd_calibration_check)

rgbd_library(rgbd_geometry SOURCES camera.cc rigid3.cc DEPS Eigen3::Eigen)
rgbd_test(camera_test SOURCES camera_test.cc DEPS rgbd_geometry)
rgbd_test(rigid3_test SOURCES rigid3_test.cc DEPS rgbd_geometry)

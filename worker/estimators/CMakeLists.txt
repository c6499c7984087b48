# Robust estimation: the RANSAC template and the minimal solvers (STYLE.md #2).
rgbd_library(rgbd_estimators SOURCES ransac.cc similarity_transform.cc DEPS rgbd_geometry Eigen3::Eigen)
rgbd_test(ransac_test SOURCES ransac_test.cc DEPS rgbd_estimators)
rgbd_test(similarity_transform_test SOURCES similarity_transform_test.cc DEPS rgbd_estimators)

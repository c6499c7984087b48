rgbd_library(rgbd_fusion SOURCES tsdf_volume.cc
  DEPS rgbd_geometry Eigen3::Eigen opencv_core Threads::Threads)
rgbd_test(tsdf_volume_test SOURCES tsdf_volume_test.cc DEPS rgbd_fusion)
rgbd_benchmark(tsdf_volume_benchmark SOURCES tsdf_volume_benchmark.cc
  DEPS rgbd_fusion opencv_imgcodecs)

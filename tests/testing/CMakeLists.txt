# Shared test helpers: the synthetic RGB-D scene generator and pose matchers.
rgbd_library(rgbd_testing SOURCES synthetic_scene.cc DEPS rgbd_geometry rgbd_dataset opencv_core opencv_imgproc)
rgbd_test(synthetic_scene_test SOURCES synthetic_scene_test.cc DEPS rgbd_testing)

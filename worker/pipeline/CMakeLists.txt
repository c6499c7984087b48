rgbd_library(rgbd_pipeline SOURCES pipeline.cc pipeline_options.cc streaming_rgb.cc depth_cut_source.cc color_camera_check.cc
  DEPS rgbd_calibration rgbd_evaluation rgbd_odometry rgbd_optimization rgbd_features rgbd_sfm rgbd_dense rgbd_fusion rgbd_meshing rgbd_export rgbd_dataset rgbd_util nlohmann_json::nlohmann_json
       opencv_calib3d opencv_imgproc)
rgbd_test(pipeline_test SOURCES pipeline_test.cc DEPS rgbd_pipeline rgbd_testing rgbd_eval)
rgbd_test(streaming_rgb_test SOURCES streaming_rgb_test.cc DEPS rgbd_pipeline rgbd_testing)
rgbd_test(depth_cut_source_test SOURCES depth_cut_source_test.cc DEPS rgbd_pipeline)
rgbd_test(color_camera_check_test SOURCES color_camera_check_test.cc DEPS rgbd_pipeline)

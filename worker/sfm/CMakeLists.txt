# Structure from motion of the RGB key frames (paper §3.3.2) and its registration into the depth model
# (§3.4, issue 8's control points): five-point relative pose, space intersection, PnP, Ceres BA.
rgbd_library(rgbd_sfm SOURCES two_view.cc bundle_adjustment.cc incremental_sfm.cc sfm_registration.cc
  DEPS rgbd_features rgbd_registration rgbd_estimators rgbd_geometry Ceres::ceres Eigen3::Eigen
       opencv_core opencv_calib3d absl::status absl::statusor absl::strings absl::str_format)
rgbd_test(two_view_test SOURCES two_view_test.cc DEPS rgbd_sfm)
rgbd_test(incremental_sfm_test SOURCES incremental_sfm_test.cc DEPS rgbd_sfm)
rgbd_test(sfm_registration_test SOURCES sfm_registration_test.cc DEPS rgbd_sfm)

# Offline measurement tool (not a test): front end + SfM + registration on a dataset, JSON out.
if(TARGET rgbd_sfm AND TARGET rgbd_dataset)
  add_executable(sfm_tool sfm_tool.cc)
  set_target_properties(sfm_tool PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bench)
  target_compile_options(sfm_tool PRIVATE ${RGBD_WARNINGS})
  target_link_libraries(sfm_tool PRIVATE rgbd_sfm rgbd_dataset rgbd_util)
endif()

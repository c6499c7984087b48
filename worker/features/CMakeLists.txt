# The RGB front end (paper §3.3.1-3.3.2): SIFT, matching, F/H RANSAC, tracks, Algorithm 1, key frames.
rgbd_library(rgbd_features SOURCES sift.cc matching.cc tracks.cc false_match_rejection.cc keyframes.cc front_end.cc
  rolling_shutter.cc track_refinement.cc
  DEPS rgbd_geometry rgbd_dataset rgbd_util rgbd_depth opencv_core opencv_imgproc opencv_features2d opencv_flann
       opencv_calib3d absl::status absl::statusor absl::strings absl::str_format)
rgbd_test(sift_test SOURCES sift_test.cc DEPS rgbd_features rgbd_testing)
rgbd_test(matching_test SOURCES matching_test.cc DEPS rgbd_features rgbd_testing)
rgbd_test(tracks_test SOURCES tracks_test.cc DEPS rgbd_features)
rgbd_test(false_match_rejection_test SOURCES false_match_rejection_test.cc DEPS rgbd_features)
rgbd_test(keyframes_test SOURCES keyframes_test.cc DEPS rgbd_features)
rgbd_test(rolling_shutter_test SOURCES rolling_shutter_test.cc DEPS rgbd_features)
rgbd_test(track_refinement_test SOURCES track_refinement_test.cc DEPS rgbd_features)
# Whole synthetic sequences through SIFT: ~20 s in Release, minutes under the sanitizers (Debug).
rgbd_test(front_end_test SOURCES front_end_test.cc DEPS rgbd_features rgbd_testing TIMEOUT 900)

# Offline measurement tool (not a test): the front end on a dataset, numbers as JSON.
add_executable(rgb_front_end_tool rgb_front_end_tool.cc)
set_target_properties(rgb_front_end_tool PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bench)
target_compile_options(rgb_front_end_tool PRIVATE ${RGBD_WARNINGS})
target_link_libraries(rgb_front_end_tool PRIVATE rgbd_features rgbd_dataset)

rgbd_library(rgbd_dataset SOURCES associate.cc dataset.cc calibration_io.cc document.cc trajectory_io.cc png_reader.cc
          image_file.cc
  DEPS rgbd_geometry rgbd_calibration_check rgbd_util opencv_core opencv_imgcodecs opencv_imgproc absl::status absl::statusor
       absl::strings deflate nlohmann_json::nlohmann_json)
rgbd_test(dataset_test SOURCES dataset_test.cc DEPS rgbd_dataset)
rgbd_test(document_test SOURCES document_test.cc DEPS rgbd_dataset)
rgbd_test(calibration_io_test SOURCES calibration_io_test.cc DEPS rgbd_dataset)
rgbd_test(png_reader_test SOURCES png_reader_test.cc DEPS rgbd_dataset)
rgbd_test(image_file_test SOURCES image_file_test.cc DEPS rgbd_dataset)
rgbd_benchmark(png_reader_benchmark SOURCES png_reader_benchmark.cc DEPS rgbd_dataset)
# A development tool (not one of the contract's programs): a registered RGB-D dataset written as a
# phone capture in Stray Scanner's layout (phone_capture_tool.cc).
add_executable(phone_capture_tool phone_capture_tool.cc)
set_target_properties(phone_capture_tool PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bench)
target_compile_options(phone_capture_tool PRIVATE ${RGBD_WARNINGS})
target_link_libraries(phone_capture_tool PRIVATE rgbd_dataset opencv_calib3d opencv_imgproc opencv_imgcodecs)

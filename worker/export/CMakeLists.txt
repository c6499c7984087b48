rgbd_library(rgbd_export SOURCES ply_io.cc draco_codec.cc gltf_io.cc file_util.cc
  DEPS rgbd_meshing draco::draco absl::status absl::statusor absl::strings
       nlohmann_json::nlohmann_json)
rgbd_test(ply_io_test SOURCES ply_io_test.cc DEPS rgbd_export)
rgbd_test(draco_codec_test SOURCES draco_codec_test.cc DEPS rgbd_export)
rgbd_test(gltf_io_test SOURCES gltf_io_test.cc DEPS rgbd_export)
rgbd_benchmark(export_benchmark SOURCES export_benchmark.cc DEPS rgbd_export opencv_imgcodecs)

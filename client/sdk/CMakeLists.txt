# rgbd_client_sdk: connecting (token, TLS), uploading datasets as sessions, and the job calls.
rgbd_library(rgbd_client_sdk SOURCES channel.cc convert.cc upload.cc jobs.cc
  DEPS rgbd_proto rgbd_codec_cv rgbd_dataset rgbd_geometry rgbd_util opencv_imgcodecs nlohmann_json::nlohmann_json
       fmt::fmt PkgConfig::XXHASH absl::status absl::statusor Threads::Threads)
# An in-process fake of the server's Capture and Jobs services, for the SDK's and the runner's tests.
if(RGBD_BUILD_TESTS)
  add_library(rgbd_client_fake_server STATIC fake_server.cc)
  target_link_libraries(rgbd_client_fake_server PUBLIC rgbd_client_sdk)
  target_compile_options(rgbd_client_fake_server PRIVATE ${RGBD_WARNINGS})
endif()
rgbd_test(upload_test SOURCES upload_test.cc DEPS rgbd_client_fake_server)
rgbd_test(jobs_test SOURCES jobs_test.cc DEPS rgbd_client_fake_server)

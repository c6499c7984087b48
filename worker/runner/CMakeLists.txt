# The worker's lease loop, heartbeats, frame source over gRPC and artifact upload.
#   rgbd_runner_core: the loop itself; it calls the pipeline through JobPipelineFn, so it builds and
#                     is tested without rgbd_pipeline (and is not rebuilt when the pipeline changes).
#   rgbd_runner:      the core plus DefaultJobPipeline (RunPipeline), what rgbd-worker links.
rgbd_library(rgbd_runner_core SOURCES runner.cc session_source.cc
  DEPS rgbd_client_sdk rgbd_codec_cv rgbd_proto spdlog::spdlog fmt::fmt PkgConfig::XXHASH Threads::Threads)
rgbd_library(rgbd_runner SOURCES default_pipeline.cc DEPS rgbd_runner_core CLI11::CLI11)
if(TARGET rgbd_runner AND TARGET rgbd_pipeline)
  target_link_libraries(rgbd_runner PUBLIC rgbd_pipeline)
  target_compile_definitions(rgbd_runner PRIVATE RGBD_RUNNER_HAVE_PIPELINE=1)
endif()
rgbd_test(runner_test SOURCES runner_test.cc DEPS rgbd_runner_core rgbd_client_fake_server)

rgbd_library(rgbd_util SOURCES process_stats.cc DEPS absl::status absl::statusor absl::strings spdlog::spdlog)

# The SQLite job queue: states, leases, heartbeats, attempts, cancel.
rgbd_library(rgbd_server_queue SOURCES sqlite_job_queue.cc
  DEPS rgbd_server_store nlohmann_json::nlohmann_json absl::strings)
rgbd_test(sqlite_job_queue_test SOURCES sqlite_job_queue_test.cc DEPS rgbd_server_queue)

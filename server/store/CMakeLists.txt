# Metadata (SQLite) and blob storage of the server. Never links OpenCV/Ceres.
rgbd_library(rgbd_server_store SOURCES sqlite_db.cc schema.cc sqlite_metadata_store.cc blob_store.cc
  DEPS SQLite::SQLite3 absl::status absl::statusor absl::strings)
rgbd_test(sqlite_metadata_store_test SOURCES sqlite_metadata_store_test.cc DEPS rgbd_server_store)
rgbd_test(blob_store_test SOURCES blob_store_test.cc DEPS rgbd_server_store)

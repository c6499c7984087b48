# Tokens (hashes only), principals and role rules.
find_package(OpenSSL REQUIRED)
rgbd_library(rgbd_server_auth SOURCES auth.cc
  DEPS rgbd_server_store OpenSSL::Crypto absl::strings)
rgbd_test(auth_test SOURCES auth_test.cc DEPS rgbd_server_auth)

# The Python example client (rgbd_client.py, /usr/bin/python3 with Debian's python3-grpcio,
# python3-protobuf and python3-xxhash; stubs generated from proto/ by protoc's
# grpc_python_plugin when the test runs), tested against a live rgbd-server and rgbd-worker.
if(RGBD_BUILD_TESTS AND TARGET rgbd-server AND TARGET rgbd-worker)
  add_test(NAME client/python/rgbd_client_test
           COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/rgbd_client_test.py
           WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
  set_tests_properties(client/python/rgbd_client_test PROPERTIES TIMEOUT 900
    LABELS "integration;python"
    ENVIRONMENT "RGBD_SOURCE_DIR=${PROJECT_SOURCE_DIR};RGBD_BINARY_DIR=${CMAKE_BINARY_DIR}")
endif()

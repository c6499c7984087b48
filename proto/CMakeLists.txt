# The public API, package rgbd.v1 (docs/api.md). One library generated from every .proto here,
# linked by the server, the worker and the client.
file(GLOB RGBD_PROTOS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/rgbd/v1/*.proto)
if(RGBD_PROTOS)
  add_library(rgbd_proto STATIC ${RGBD_PROTOS})
  target_link_libraries(rgbd_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)
  target_include_directories(rgbd_proto PUBLIC ${CMAKE_CURRENT_BINARY_DIR})
  protobuf_generate(TARGET rgbd_proto LANGUAGE cpp IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
                    PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})
  protobuf_generate(TARGET rgbd_proto LANGUAGE grpc GENERATE_EXTENSIONS .grpc.pb.h .grpc.pb.cc
                    PLUGIN "protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>"
                    IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR} PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})
endif()

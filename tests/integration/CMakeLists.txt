# Integration tests on loopback (127.0.0.1, port 0). Server tests: server_*_test.cc.
# Other engineers: add your tests here additively (one rgbd_test line each).
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
set(RGBD_SERVER_IT_DEPS rgbd_server_app rgbd_codec_cv rgbd_dataset rgbd_proto PkgConfig::HTTPLIB)
rgbd_test(server_capture_test SOURCES server_capture_test.cc DEPS ${RGBD_SERVER_IT_DEPS}
  LABELS integration)
rgbd_test(server_jobs_test SOURCES server_jobs_test.cc DEPS ${RGBD_SERVER_IT_DEPS}
  LABELS integration)
rgbd_test(server_restart_test SOURCES server_restart_test.cc DEPS ${RGBD_SERVER_IT_DEPS}
  LABELS integration)
if(TARGET server_restart_test AND TARGET rgbd-server)
  add_dependencies(server_restart_test rgbd-server)
endif()
# Client (client engineer): the SDK and the real rgbd-server / rgbd-worker / rgbd binaries.
if(TARGET rgbd_client_sdk AND TARGET rgbd_runner_core)
  rgbd_test(client_upload_test SOURCES client_upload_test.cc DEPS rgbd_client_sdk rgbd_runner_core
    LABELS integration TIMEOUT 600)
  if(TARGET client_upload_test AND TARGET rgbd-server)
    add_dependencies(client_upload_test rgbd-server)
  endif()
endif()
if(TARGET rgbd_client_sdk AND TARGET rgbd_runner_core)
  rgbd_test(client_worker_test SOURCES client_worker_test.cc DEPS rgbd_client_sdk rgbd_runner_core
    LABELS integration TIMEOUT 300)
  if(TARGET client_worker_test AND TARGET rgbd-server)
    add_dependencies(client_worker_test rgbd-server)
  endif()
endif()
if(TARGET rgbd_client_sdk)
  rgbd_test(e2e_jobs_test SOURCES e2e_jobs_test.cc DEPS rgbd_util draco::draco nlohmann_json::nlohmann_json
    LABELS integration e2e TIMEOUT 900)
  foreach(program IN ITEMS rgbd rgbd-server rgbd-worker)
    if(TARGET e2e_jobs_test AND TARGET ${program})
      add_dependencies(e2e_jobs_test ${program})
    endif()
  endforeach()
endif()
if(TARGET rgbd_client_sdk)
  rgbd_test(client_cli_test SOURCES client_cli_test.cc DEPS rgbd_util nlohmann_json::nlohmann_json
    LABELS integration TIMEOUT 300)
  foreach(program IN ITEMS rgbd rgbd-server)
    if(TARGET client_cli_test AND TARGET ${program})
      add_dependencies(client_cli_test ${program})
    endif()
  endforeach()
endif()
# Issue 26: `rgbd delete` against the real rgbd-server (no worker).
if(TARGET rgbd_client_sdk)
  rgbd_test(client_delete_test SOURCES client_delete_test.cc DEPS rgbd_util nlohmann_json::nlohmann_json
    LABELS integration TIMEOUT 120)
  foreach(program IN ITEMS rgbd rgbd-server)
    if(TARGET client_delete_test AND TARGET ${program})
      add_dependencies(client_delete_test ${program})
    endif()
  endforeach()
endif()
# Service (issue 4): kill -9 the server mid-job with real workers, restart, the job still succeeds.
if(TARGET rgbd_client_sdk)
  rgbd_test(e2e_server_crash_test SOURCES e2e_server_crash_test.cc DEPS rgbd_util nlohmann_json::nlohmann_json
    LABELS integration e2e TIMEOUT 600)
  foreach(program IN ITEMS rgbd rgbd-server rgbd-worker)
    if(TARGET e2e_server_crash_test AND TARGET ${program})
      add_dependencies(e2e_server_crash_test ${program})
    endif()
  endforeach()
endif()
# Service (issue 11): auth rules and per-token limits; the crash test (8 uploads, kill -9 at random).
rgbd_test(server_trust_test SOURCES server_trust_test.cc DEPS ${RGBD_SERVER_IT_DEPS}
  LABELS integration)
rgbd_test(server_crash_test SOURCES server_crash_test.cc DEPS ${RGBD_SERVER_IT_DEPS}
  LABELS integration TIMEOUT 300)
# Issue 26: deletion, expiry, retention, crash-safe deletion, the byte limit on one stream and
# revocation of open streams (in-process server).
rgbd_test(server_lifecycle_test SOURCES server_lifecycle_test.cc DEPS ${RGBD_SERVER_IT_DEPS}
  LABELS integration)
if(TARGET server_lifecycle_test AND TARGET rgbd-server)
  add_dependencies(server_lifecycle_test rgbd-server)
endif()
if(TARGET server_crash_test AND TARGET rgbd-server)
  add_dependencies(server_crash_test rgbd-server)
endif()
# Service (issue 26): the HTTP gateway against hostile clients: slow headers, connection caps,
# keep-alive limits, RFC 9110 ranges on real artifacts, JSON 404s and raw-path routing.
rgbd_test(server_http_test SOURCES server_http_test.cc DEPS ${RGBD_SERVER_IT_DEPS} nlohmann_json::nlohmann_json
  LABELS integration TIMEOUT 120)
# Live mode (issue 13): live uploads at 30 Hz with previews, a worker killed mid-scan, a client
# that disconnects and resumes; the real rgbd-server, rgbd-worker and rgbd binaries.
if(TARGET rgbd_client_sdk AND TARGET rgbd_eval)
  rgbd_test(live_test SOURCES live_test.cc DEPS rgbd_client_sdk rgbd_eval rgbd_dataset draco::draco
    nlohmann_json::nlohmann_json LABELS integration e2e TIMEOUT 600)
  foreach(program IN ITEMS rgbd rgbd-server rgbd-worker)
    if(TARGET live_test AND TARGET ${program})
      add_dependencies(live_test ${program})
    endif()
  endforeach()
endif()
# Service (issues 11, 12): /metrics counters, gRPC health + reflection, /readyz, server-side
# deadlines, full / unwritable disk. The probe messages (probes/grpc_probes.proto) are generated
# here, for this test only.
if(RGBD_BUILD_TESTS)
  add_library(rgbd_grpc_probes STATIC probes/grpc_probes.proto)
  target_link_libraries(rgbd_grpc_probes PUBLIC protobuf::libprotobuf)
  target_include_directories(rgbd_grpc_probes PUBLIC ${CMAKE_CURRENT_BINARY_DIR})
  protobuf_generate(TARGET rgbd_grpc_probes LANGUAGE cpp IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
                    PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})
  rgbd_test(server_ops_test SOURCES server_ops_test.cc DEPS ${RGBD_SERVER_IT_DEPS} rgbd_grpc_probes
    LABELS integration)
endif()
# Service (issue 12): the deployment files (deploy/: systemd, Dockerfile, compose, Kubernetes and
# KEDA manifests, config examples) parsed and checked against the code (python3-yaml).
if(RGBD_BUILD_TESTS)
  add_test(NAME deploy/deploy_test COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/deploy/deploy_test.py
           WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
  set_tests_properties(deploy/deploy_test PROPERTIES TIMEOUT 60 LABELS "deploy")
endif()
# Hardening of the inputs (issue 26): acks without waiting for the next frame, frame timestamps,
# CreateSession's checks, the local workers' token kept out of argv (server_inputs_test); the CLI
# against a window of one, a PNG header of 100000x100000 and control characters in names
# (client_inputs_test, the real rgbd and rgbd-server binaries).
rgbd_test(server_inputs_test SOURCES server_inputs_test.cc DEPS ${RGBD_SERVER_IT_DEPS}
  LABELS integration)
if(TARGET rgbd_client_sdk)
  rgbd_test(client_inputs_test SOURCES client_inputs_test.cc DEPS rgbd_client_sdk nlohmann_json::nlohmann_json
    LABELS integration TIMEOUT 300)
  foreach(program IN ITEMS rgbd rgbd-server)
    if(TARGET client_inputs_test AND TARGET ${program})
      add_dependencies(client_inputs_test ${program})
    endif()
  endforeach()
endif()

include(GoogleTest)

add_library(deltavol_test_support STATIC support/shapes.cc support/patches.cc)
target_include_directories(deltavol_test_support PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(deltavol_test_support PUBLIC deltavol::common deltavol::mesh deltavol::synth
                                             TBB::tbb)

function(deltavol_test name)
  add_executable(${name} ${ARGN})
  deltavol_warnings(${name})
  target_link_libraries(${name} PRIVATE deltavol_test_support deltavol::io deltavol::mesh
                                        deltavol::spatial deltavol::pipeline deltavol::synth
                                        GTest::gmock GTest::gtest GTest::gtest_main)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)
endfunction()

# One test executable per engine stage; tests/engine/ mirrors engine/.
deltavol_test(common_test engine/common/status_test.cc)
deltavol_test(io_test engine/io/stl_test.cc engine/io/obj_test.cc engine/io/ply_test.cc
                      engine/io/cancel_test.cc engine/io/cloud_test.cc engine/io/writers_test.cc)
deltavol_test(mesh_test engine/mesh/weld_test.cc engine/mesh/topology_test.cc
                        engine/mesh/normals_test.cc engine/mesh/refine_test.cc)
deltavol_test(spatial_test engine/spatial/point_triangle_test.cc
                           engine/spatial/closest_point_index_test.cc
                           engine/spatial/deviation_test.cc engine/spatial/point_grid_test.cc
                           engine/spatial/sparse_grid_test.cc)
deltavol_test(preprocess_test engine/preprocess/outlier_removal_test.cc
                              engine/preprocess/point_normals_test.cc)
deltavol_test(registration_test engine/registration/icp_test.cc
                                engine/registration/robust_registration_test.cc)
deltavol_test(segmentation_test engine/segmentation/segmentation_test.cc
                                engine/segmentation/wall_share_test.cc)
deltavol_test(offset_test engine/offset/mesh_offset_test.cc
                          engine/offset/least_squares_offset_test.cc)
deltavol_test(volume_test engine/volume/delta_volume_test.cc engine/volume/scan_shell_test.cc
                          engine/volume/hole_fill_test.cc engine/volume/enclosed_test.cc
                          engine/volume/winding_test.cc engine/volume/grid_box_test.cc)
deltavol_test(pipeline_test engine/pipeline/pipeline_test.cc engine/pipeline/settings_json_test.cc
                            engine/pipeline/outputs_test.cc)
target_link_libraries(pipeline_test PRIVATE lib3mf::lib3mf PNG::PNG)
target_compile_definitions(pipeline_test PRIVATE DELTAVOL_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
deltavol_test(synth_test engine/synth/synth_test.cc)

# End-to-end: the deltavol binary itself (exit codes, files, JSON output).
add_executable(cli_test cli/cli_support.cc cli/inspect_cli_test.cc cli/run_cli_test.cc
                        cli/remote_cli_test.cc)
target_include_directories(cli_test PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(cli_test PRIVATE deltavol_test_support deltavol::io GTest::gmock GTest::gtest
                                       GTest::gtest_main)
target_compile_definitions(cli_test PRIVATE DELTAVOL_BIN="$<TARGET_FILE:deltavol>"
                                            DELTAVOLD_BIN="$<TARGET_FILE:deltavold>"
                                            DELTAVOL_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(cli_test deltavol deltavold)
gtest_discover_tests(cli_test DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)

# PostgreSQL for the tests (a database each, or a server of their own).
add_library(deltavol_pg_test_support STATIC server/postgres_support.cc)
target_include_directories(deltavol_pg_test_support PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
deltavol_warnings(deltavol_pg_test_support)
target_link_libraries(deltavol_pg_test_support PUBLIC deltavol_test_support PostgreSQL::PostgreSQL
                                               GTest::gtest)
target_compile_definitions(deltavol_pg_test_support PRIVATE
  DELTAVOL_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

# deviation.ply through an independent reader (Open3D's tensor PLY reader).
add_test(NAME deviation_open3d
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/cli/deviation_open3d_test.py
          $<TARGET_FILE:deltavol> ${CMAKE_CURRENT_BINARY_DIR})

# report.html in headless Chromium: rendered text and decoded pictures.
add_test(NAME report_html_chromium
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/cli/report_html_test.py
          $<TARGET_FILE:deltavol> /usr/bin/chromium ${CMAKE_CURRENT_BINARY_DIR})
set_tests_properties(report_html_chromium PROPERTIES TIMEOUT 300)

# The daemon's queue page (deltavold --http-listen) in headless Chromium, jobs in every state.
add_test(NAME queue_page_chromium
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/server/queue_page_test.py
          $<TARGET_FILE:deltavol> $<TARGET_FILE:deltavold> /usr/bin/chromium
          ${CMAKE_CURRENT_BINARY_DIR})
set_tests_properties(queue_page_chromium PROPERTIES TIMEOUT 300)

# The daemon in process (port 0): every RPC and error code, against the local pipeline; the
# job-store conformance suite on SQLite and PostgreSQL.
add_executable(server_test server/server_support.cc server/cas_rpc_test.cc
                           server/disk_blob_store_test.cc
                           server/jobs_rpc_test.cc server/convert_test.cc
                           server/mesh_cache_test.cc server/job_store_test.cc
                           server/trace_context_test.cc server/queue_html_test.cc
                           server/security_test.cc server/scheduler_test.cc)
target_include_directories(server_test PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
target_compile_definitions(server_test PRIVATE DELTAVOL_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
deltavol_warnings(server_test)
target_link_libraries(server_test PRIVATE deltavol_test_support deltavol::server
                                          deltavol::client_rpc deltavol::synth deltavol::io
                                          deltavol_pg_test_support SQLite::SQLite3
                                          GTest::gmock GTest::gtest GTest::gtest_main)
gtest_discover_tests(server_test DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)

# A test of the deltavold binary as a process: name, its test file, the support library, the
# ctest timeout in seconds.
function(deltavol_process_test name source support timeout)
  add_executable(${name} server/server_support.cc ${source})
  target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  deltavol_warnings(${name})
  target_link_libraries(${name} PRIVATE ${support} deltavol::server deltavol::client_rpc
                                        deltavol::synth deltavol::io GTest::gtest GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE
    DELTAVOLD_BIN="$<TARGET_FILE:deltavold>" DELTAVOL_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  add_dependencies(${name} deltavold)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT ${timeout})
endfunction()

# SIGKILL and restart, SIGTERM, the systemd unit's ExecStart.
deltavol_process_test(daemon_process_test server/daemon_process_test.cc deltavol_test_support 300)
# Load and faults (issue 15): 100 clients x 3 jobs, a resetting relay under an upload, SIGTERM
# under load, a poison job.
deltavol_process_test(load_fault_test server/load_fault_test.cc deltavol_test_support 600)
# Replicas on one PostgreSQL: SIGKILL of one, a PostgreSQL restart, a paused replica fenced off
# (issue 18).
deltavol_process_test(replicas_test server/replicas_test.cc deltavol_pg_test_support 900)

# Kubernetes and compose manifests: the fields that matter, and only real deltavold options.
add_test(NAME deploy_manifests
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/deploy/manifests_test.py
          ${PROJECT_SOURCE_DIR} $<TARGET_FILE:deltavold>)

add_test(NAME deploy_check
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/deploy_check.sh ${PROJECT_SOURCE_DIR}
          $<TARGET_FILE:deltavold> $<TARGET_FILE:deltavol>)

# The Python client example against a real daemon (Debian's python3-grpcio).
add_test(NAME python_client_test
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/python_client_test.sh $<TARGET_FILE:deltavold>
          $<TARGET_FILE:deltavol> ${PROJECT_BINARY_DIR}/client/python/gen ${PROJECT_SOURCE_DIR})
set_tests_properties(python_client_test PROPERTIES TIMEOUT 300)

# Ground truth of a generated case at the pose the pipeline found (scripts/accuracy.sh).
add_executable(truth_at_pose tools/truth_at_pose.cc)
deltavol_warnings(truth_at_pose)
target_link_libraries(truth_at_pose PRIVATE deltavol::io deltavol::mesh deltavol::synth)

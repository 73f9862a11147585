# Benchmarks print JSON on stdout. They are built with the project but not run by ctest.
add_library(deltavol_bench_support STATIC bench_support.cc)
target_include_directories(deltavol_bench_support PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(deltavol_bench_support PUBLIC deltavol::common deltavol::synth)

add_executable(io_bench io_bench.cc)
target_link_libraries(io_bench PRIVATE deltavol_bench_support deltavol::io benchmark::benchmark)

add_executable(closest_point_bench closest_point_bench.cc naive_closest.cc)
target_link_libraries(closest_point_bench PRIVATE deltavol_bench_support deltavol::io
                                                  deltavol::mesh deltavol::spatial embree)
target_compile_definitions(closest_point_bench PRIVATE
  DELTAVOL_OPEN3D_SCRIPT="${CMAKE_CURRENT_SOURCE_DIR}/open3d_closest.py")

add_executable(pipeline_bench pipeline_bench.cc)
target_link_libraries(pipeline_bench PRIVATE deltavol_bench_support deltavol::pipeline
                                             deltavol::synth)

add_executable(registration_bench registration_bench.cc)
target_link_libraries(registration_bench PRIVATE deltavol_bench_support deltavol::registration
                                                 deltavol::io deltavol::synth)
target_compile_definitions(registration_bench PRIVATE
  DELTAVOL_OPEN3D_REG_SCRIPT="${CMAKE_CURRENT_SOURCE_DIR}/open3d_registration.py")

add_executable(daemon_bench daemon_bench.cc)
target_link_libraries(daemon_bench PRIVATE deltavol_bench_support deltavol::server
                                           deltavol::client_rpc deltavol::synth deltavol::io)

add_executable(scan_bench scan_bench.cc)
target_link_libraries(scan_bench PRIVATE deltavol_bench_support deltavol::volume
                                         deltavol::registration deltavol::synth)

# The whole job through the deltavol binary, against Open3D's bare steps on the same files.
add_executable(job_bench job_bench.cc)
target_link_libraries(job_bench PRIVATE deltavol_bench_support deltavol::common TBB::tbb)
target_compile_definitions(job_bench PRIVATE DELTAVOL_BIN="$<TARGET_FILE:deltavol>"
  DELTAVOL_OPEN3D_JOB_SCRIPT="${CMAKE_CURRENT_SOURCE_DIR}/open3d_job.py")
add_dependencies(job_bench deltavol)

# Claims and commits per second of the job stores: PostgreSQL with 1-3 replicas, SQLite.
add_executable(queue_bench queue_bench.cc)
target_link_libraries(queue_bench PRIVATE deltavol_bench_support deltavol::server)
target_compile_definitions(queue_bench PRIVATE
  DELTAVOL_PG_SCRIPT="${PROJECT_SOURCE_DIR}/scripts/pg-throwaway.sh")

foreach(target deltavol_bench_support io_bench closest_point_bench pipeline_bench registration_bench daemon_bench scan_bench job_bench queue_bench)
  deltavol_warnings(${target})
endforeach()

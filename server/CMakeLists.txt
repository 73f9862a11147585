# deltavold: storage (blob store, job store), queue (scheduler, events), service (gRPC handlers,
# convert.* between proto and engine types), and the daemon binary.
add_library(deltavol_server STATIC
  common/log.cc
  common/metrics.cc
  storage/disk_blob_store.cc
  storage/job_store.cc
  storage/open_job_store.cc
  storage/postgres_job_store.cc
  storage/sqlite_job_store.cc
  queue/job_events.cc
  queue/scheduler.cc
  service/convert.cc
  service/submit_validation.cc
  service/mesh_cache.cc
  service/executor.cc
  service/cas_service.cc
  service/jobs_service.cc
  service/trace_metadata.cc
  security/auth.cc
  security/tls.cc
  web/queue_html.cc
  web/queue_page.cc
  daemon.cc)
add_library(deltavol::server ALIAS deltavol_server)
deltavol_warnings(deltavol_server)
target_compile_features(deltavol_server PUBLIC cxx_std_20)
target_include_directories(deltavol_server PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_compile_definitions(deltavol_server PUBLIC DELTAVOL_VERSION="${PROJECT_VERSION}")
target_link_libraries(deltavol_server
  PUBLIC deltavol::proto deltavol::digest deltavol::trace deltavol::pipeline gRPC::grpc++ spdlog::spdlog
         SQLite::SQLite3 PostgreSQL::PostgreSQL
  PRIVATE gRPC::grpc++_reflection TBB::tbb prometheus-cpp::core prometheus-cpp::pull
          civetweb::civetweb OpenSSL::Crypto)

add_executable(deltavold main.cc)
deltavol_warnings(deltavold)
target_link_libraries(deltavold PRIVATE deltavol::server CLI11::CLI11)

install(TARGETS deltavold RUNTIME DESTINATION bin)

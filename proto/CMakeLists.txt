# deltavol_proto: C++ messages and gRPC stubs of proto/deltavol/v1 (and the google.rpc error
# details the server attaches), generated at build time with protoc + grpc_cpp_plugin.
set(DELTAVOL_PROTOS
  ${CMAKE_CURRENT_SOURCE_DIR}/deltavol/v1/cas.proto
  ${CMAKE_CURRENT_SOURCE_DIR}/deltavol/v1/settings.proto
  ${CMAKE_CURRENT_SOURCE_DIR}/deltavol/v1/jobs.proto
  ${CMAKE_CURRENT_SOURCE_DIR}/google/rpc/status.proto
  ${CMAKE_CURRENT_SOURCE_DIR}/google/rpc/error_details.proto
  ${CMAKE_CURRENT_SOURCE_DIR}/grpc/health/v1/health.proto)
set(DELTAVOL_PROTOS ${DELTAVOL_PROTOS} PARENT_SCOPE)

add_library(deltavol_proto STATIC ${DELTAVOL_PROTOS})
add_library(deltavol::proto ALIAS deltavol_proto)
target_compile_features(deltavol_proto PUBLIC cxx_std_20)
target_link_libraries(deltavol_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)
target_include_directories(deltavol_proto PUBLIC ${CMAKE_CURRENT_BINARY_DIR})
set_target_properties(deltavol_proto PROPERTIES POSITION_INDEPENDENT_CODE ON)

protobuf_generate(TARGET deltavol_proto LANGUAGE cpp
  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})
protobuf_generate(TARGET deltavol_proto LANGUAGE grpc
  GENERATE_EXTENSIONS .grpc.pb.h .grpc.pb.cc
  PLUGIN "protoc-gen-grpc=\$<TARGET_FILE:gRPC::grpc_cpp_plugin>"
  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})

# Digest helpers (SHA-256 via OpenSSL libcrypto), used by the daemon and the client.
add_library(deltavol_digest STATIC digest/digest.cc)
add_library(deltavol::digest ALIAS deltavol_digest)
deltavol_warnings(deltavol_digest)
target_include_directories(deltavol_digest PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(deltavol_digest PUBLIC deltavol::proto deltavol::common
                      PRIVATE OpenSSL::Crypto)

# Trace context and request ids in gRPC metadata (proto/trace), used by the daemon and the client.
add_library(deltavol_trace STATIC trace/trace_context.cc)
add_library(deltavol::trace ALIAS deltavol_trace)
deltavol_warnings(deltavol_trace)
target_compile_features(deltavol_trace PUBLIC cxx_std_20)
target_include_directories(deltavol_trace PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})

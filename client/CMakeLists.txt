# The client library (gRPC, through proto/ only) and the deltavol command-line tool.
add_library(deltavol_client_rpc STATIC rpc/client.cc)
add_library(deltavol::client_rpc ALIAS deltavol_client_rpc)
deltavol_warnings(deltavol_client_rpc)
target_include_directories(deltavol_client_rpc PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(deltavol_client_rpc PUBLIC deltavol::proto deltavol::digest
                      PRIVATE deltavol::io deltavol::trace gRPC::grpc++)

add_subdirectory(cli)
add_subdirectory(python)

add_executable(deltavol main.cc args.cc inputs.cc inspect.cc run.cc settings_flags.cc settings_cmd.cc
                        synth_cmd.cc remote.cc
                        remote_common.cc batch.cc)
target_include_directories(deltavol PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/..)
deltavol_warnings(deltavol)
target_link_libraries(deltavol PRIVATE deltavol::io deltavol::mesh deltavol::spatial deltavol::pipeline
                                       deltavol::synth deltavol::client_rpc spdlog::spdlog
                                       CLI11::CLI11)
target_compile_definitions(deltavol PRIVATE DELTAVOL_VERSION="${PROJECT_VERSION}")

install(TARGETS deltavol RUNTIME DESTINATION bin)

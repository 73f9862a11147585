# The engine: a pure geometry library (Eigen, TBB, Embree; no gRPC, no protobuf), one target per
# pipeline stage. Include paths are relative to engine/ ("io/mesh_io.h").

function(deltavol_engine_library name)
  cmake_parse_arguments(ARG "" "" "SOURCES;PUBLIC;PRIVATE" ${ARGN})
  add_library(deltavol_${name} ${ARG_SOURCES})
  add_library(deltavol::${name} ALIAS deltavol_${name})
  target_compile_features(deltavol_${name} PUBLIC cxx_std_20)
  target_include_directories(deltavol_${name} PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
  target_compile_options(deltavol_${name} PRIVATE -Wall -Wextra)
  target_link_libraries(deltavol_${name} PUBLIC ${ARG_PUBLIC} PRIVATE ${ARG_PRIVATE})
endfunction()

deltavol_engine_library(common
  SOURCES common/status.cc common/geometry.cc common/json_writer.cc common/memory.cc
  PUBLIC Eigen3::Eigen TBB::tbb)

deltavol_engine_library(io
  SOURCES io/file_buffer.cc io/mesh_io.cc io/cloud_io.cc io/stl_reader.cc io/obj_reader.cc
          io/ply_reader.cc io/pcd_reader.cc io/xyz_reader.cc io/writers.cc
  PUBLIC deltavol::common)

deltavol_engine_library(mesh
  SOURCES mesh/weld.cc mesh/topology.cc mesh/normals.cc mesh/analysis.cc
  PUBLIC deltavol::common)

# Embree is a PRIVATE dependency: no public header includes it.
deltavol_engine_library(spatial
  SOURCES spatial/point_triangle.cc spatial/morton.cc spatial/closest_point_index.cc spatial/deviation.cc
  PUBLIC deltavol::mesh
  PRIVATE embree)

# The engine: a pure geometry library (Eigen, TBB, Embree; no gRPC, no protobuf), one target per
# pipeline stage. Include paths are relative to engine/ ("io/mesh_io.h").

function(deltavol_engine_library name)
  cmake_parse_arguments(ARG "" "" "SOURCES;PUBLIC;PRIVATE" ${ARGN})
  add_library(deltavol_${name} ${ARG_SOURCES})
  add_library(deltavol::${name} ALIAS deltavol_${name})
  target_compile_features(deltavol_${name} PUBLIC cxx_std_20)
  target_include_directories(deltavol_${name} PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
  deltavol_warnings(deltavol_${name})
  target_link_libraries(deltavol_${name} PUBLIC ${ARG_PUBLIC} PRIVATE ${ARG_PRIVATE})
endfunction()

deltavol_engine_library(common
  SOURCES common/status.cc common/geometry.cc common/json_writer.cc common/json_value.cc common/memory.cc
  PUBLIC Eigen3::Eigen TBB::tbb)

deltavol_engine_library(io
  SOURCES io/file_buffer.cc io/mesh_io.cc io/cloud_io.cc io/stl_reader.cc io/obj_reader.cc
          io/ply_reader.cc io/pcd_reader.cc io/xyz_reader.cc io/writers.cc io/threemf.cc io/png.cc
  PUBLIC deltavol::common
  PRIVATE lib3mf::lib3mf PNG::PNG)

deltavol_engine_library(mesh
  SOURCES mesh/weld.cc mesh/topology.cc mesh/normals.cc mesh/analysis.cc mesh/submesh.cc
          mesh/refine.cc
  PUBLIC deltavol::common)

# Embree is a PRIVATE dependency: no public header includes it.
deltavol_engine_library(spatial
  SOURCES spatial/point_triangle.cc spatial/morton.cc spatial/closest_point_index.cc spatial/deviation.cc
          spatial/point_kdtree.cc spatial/ray_caster.cc spatial/point_grid.cc spatial/sparse_grid.cc spatial/crop.cc
  PUBLIC deltavol::mesh
  PRIVATE embree nanoflann::nanoflann)

deltavol_engine_library(preprocess
  SOURCES preprocess/outlier_removal.cc preprocess/mesh_sampling.cc preprocess/point_normals.cc
  PUBLIC deltavol::spatial)

deltavol_engine_library(registration
  SOURCES registration/icp.cc registration/robust_registration.cc
  PUBLIC deltavol::spatial deltavol::preprocess)

deltavol_engine_library(segmentation
  SOURCES segmentation/segmentation.cc segmentation/wall_share.cc
  PUBLIC deltavol::spatial)

deltavol_engine_library(offset
  SOURCES offset/mesh_offset.cc offset/least_squares_offset.cc
  PUBLIC deltavol::spatial)

deltavol_engine_library(volume
  SOURCES volume/delta_volume.cc volume/scan_shell.cc volume/grid_box.cc volume/max_zero_set.cc volume/hole_fill.cc volume/winding.cc
          volume/enclosed.cc
  PUBLIC deltavol::offset deltavol::spatial deltavol::preprocess)

deltavol_engine_library(pipeline
  SOURCES pipeline/pipeline.cc pipeline/input_checks.cc pipeline/region_fit.cc
          pipeline/damage_clusters.cc pipeline/construction.cc pipeline/settings_json.cc
          pipeline/settings_doc.cc
          pipeline/report.cc pipeline/validate.cc pipeline/repair.cc pipeline/deviation.cc pipeline/uncertainty.cc
          pipeline/report_html.cc pipeline/pictures.cc
  PUBLIC deltavol::io deltavol::preprocess deltavol::registration deltavol::segmentation deltavol::offset
         deltavol::volume)

# Synthetic cases with ground truth (deltavol synth, tests, benchmarks).
deltavol_engine_library(synth
  SOURCES synth/synth.cc synth/tools.cc synth/shapes.cc
  PUBLIC deltavol::spatial deltavol::mesh)

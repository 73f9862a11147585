// One repair, from input bytes to output files: what `deltavol run` does and what each of the
// daemon's jobs runs, so that a repair gives the same report and the same STL bytes wherever it
// runs.
//
//   PrepareMesh: parse + weld + closest-point index (the daemon caches the result per mesh digest)
//   PrepareScan: parse
//   RunRepair:   pipeline::Run, then report.json and the STL files (binary, mm, output frame)
#pragma once

#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "common/cancel.h"
#include "common/status.h"
#include "io/cloud_io.h"
#include "io/mesh_io.h"
#include "io/read_settings.h"
#include "mesh/weld.h"
#include "pipeline/pipeline.h"
#include "pipeline/report.h"

namespace deltavol::pipeline {

// A reference mesh ready for any number of jobs (immutable, shared between threads).
struct PreparedMesh {
  std::string name;    // file name or digest, used in messages and in the report
  std::string format;  // what the reader detected ("stl-binary", ...)
  uint64_t input_faces = 0;
  io::Warnings warnings;
  std::shared_ptr<const spatial::ClosestPointIndex> index;  // owns the welded mesh
  uint64_t memory_bytes() const;  // index + BVH, for the daemon's cache budget
};

// Parses `data` (format kAuto: from `name`'s extension, then the content), welds it with `weld`
// and builds the closest-point index. INVALID_ARGUMENT for unparsable input or a mesh with no
// valid triangle after welding.
StatusOr<std::shared_ptr<const PreparedMesh>> PrepareMesh(std::string_view data,
                                                          const std::string& name,
                                                          io::MeshFormat format,
                                                          const io::ReadSettings& read,
                                                          const mesh::WeldSettings& weld);

struct PreparedScan {
  std::string name;
  io::CloudReadResult read;
};

// INVALID_ARGUMENT for unparsable input or a scan with no points.
StatusOr<PreparedScan> PrepareScan(std::string_view data, const std::string& name,
                                   io::CloudFormat format, const io::ReadSettings& read);

struct OutputFile {
  std::string name;   // "delta.stl", "region-<k>.stl", "excess-<k>.stl", and with
                      // PipelineSettings::outputs "delta.3mf", "deviation.ply"
  std::string bytes;  // binary STL, 3MF package, binary PLY
};

struct RepairOutput {
  PipelineResult result;
  std::string report_json;        // docs/report.md; names the files below
  std::vector<OutputFile> files;  // delta.stl first, then regions, excess regions, delta.3mf,
                                  // deviation.ply (the last two when selected)
};

// pipeline::Run on a prepared mesh and scan, then the outputs. Errors as pipeline::Run.
StatusOr<RepairOutput> RunRepair(const PreparedMesh& mesh, const PreparedScan& scan,
                                 const PipelineSettings& settings,
                                 const std::optional<registration::Transform>& initial_T_mesh_scan,
                                 const ProgressFn& progress, const CancelToken* cancel);

}  // namespace deltavol::pipeline

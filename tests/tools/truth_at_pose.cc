// truth_at_pose CASE_DIR REPORT_JSON: the true delta and excess volumes of a generated case
// (deltavol synth) relative to its reference mesh, with the scan placed by the pose the pipeline
// found instead of the true one. For symmetric parts (sphere, cylinder) the surface does not fix
// the pose about the axis, so the found pose can turn the dents onto other facets of the
// tessellated mesh; gt.json's *_vs_ref volumes assume the true pose. Only meaningful when the
// found pose differs from the true one by a symmetry of the part (the tool prints both poses'
// volumes and the rotation between them). Used by scripts/accuracy.sh. Prints JSON.
#include <Eigen/Geometry>
#include <cstdio>
#include <string>

#include "common/json_value.h"
#include "io/file_buffer.h"
#include "io/mesh_io.h"
#include "mesh/weld.h"
#include "synth/synth.h"

namespace deltavol {
namespace {

StatusOr<JsonValue> ReadJson(const std::string& path) {
  DELTAVOL_ASSIGN_OR_RETURN(io::FileContents f, io::ReadFile(path, 64 << 20));
  StatusOr<JsonValue> v = ParseJson(f.view());
  if (!v.ok()) return InvalidArgumentError(path + ": " + v.status().message());
  return v;
}

StatusOr<Eigen::Matrix4d> Matrix(const JsonValue* m, const std::string& what) {
  if (!m || !m->is_array() || m->items().size() != 4)
    return InvalidArgumentError(what + ": not 4x4");
  Eigen::Matrix4d T;
  for (int r = 0; r < 4; ++r) {
    const JsonValue& row = m->items()[r];
    if (!row.is_array() || row.items().size() != 4) return InvalidArgumentError(what + ": not 4x4");
    for (int c = 0; c < 4; ++c) T(r, c) = row.items()[c].as_number();
  }
  return T;
}

StatusOr<Vec3> Vector(const JsonValue& ball, const char* key) {
  const JsonValue* v = ball.Find(key);
  if (!v || !v->is_array() || v->items().size() != 3) {
    return InvalidArgumentError(std::string("gt.json: ") + key + " missing");
  }
  return Vec3(v->items()[0].as_number(), v->items()[1].as_number(), v->items()[2].as_number());
}

// Sum over the balls of `key` (dents or bumps) of their volume inside the mesh, each ball moved
// by D. Bumps count the part of the ball outside the mesh.
StatusOr<double> Balls(const JsonValue& gt, const char* key, const TriangleMesh& ref,
                       const Eigen::Matrix4d& D, bool outside) {
  const JsonValue* balls = gt.Find(key);
  double total = 0;
  if (!balls || !balls->is_array()) return total;
  const Eigen::Matrix3d R = D.topLeftCorner<3, 3>();
  const Vec3 t = D.topRightCorner<3, 1>();
  for (const JsonValue& b : balls->items()) {
    DELTAVOL_ASSIGN_OR_RETURN(const Vec3 c, Vector(b, "ball_center"));
    DELTAVOL_ASSIGN_OR_RETURN(const Vec3 n, Vector(b, "surface_normal"));
    const JsonValue* r = b.Find("ball_radius_mm");
    if (!r || !r->is_number()) return InvalidArgumentError("gt.json: ball_radius_mm missing");
    const double radius = r->as_number();
    DELTAVOL_ASSIGN_OR_RETURN(const double in,
                              synth::BallVolumeInMesh(ref, R * c + t, radius, R * n));
    total += outside ? 4.0 / 3.0 * M_PI * radius * radius * radius - in : in;
  }
  return total;
}

Status Run(const std::string& dir, const std::string& report_path) {
  DELTAVOL_ASSIGN_OR_RETURN(const JsonValue gt, ReadJson(dir + "/gt.json"));
  DELTAVOL_ASSIGN_OR_RETURN(const JsonValue report, ReadJson(report_path));
  DELTAVOL_ASSIGN_OR_RETURN(const Eigen::Matrix4d T_true,
                            Matrix(gt.Find("T_mesh_scan"), "gt.json"));
  DELTAVOL_ASSIGN_OR_RETURN(
      const Eigen::Matrix4d T_found,
      Matrix(report.Path({"registration", "T_mesh_scan"}), "report.json registration"));
  DELTAVOL_ASSIGN_OR_RETURN(io::MeshReadResult read, io::ReadMesh(dir + "/ref.stl"));
  DELTAVOL_ASSIGN_OR_RETURN(mesh::WeldResult welded, mesh::WeldMesh(read.mesh));
  // A ref-frame point seen through the found pose: p_found = T_found T_true^-1 p_ref.
  const Eigen::Matrix4d D = T_found * T_true.inverse();
  const double angle =
      Eigen::AngleAxisd(Eigen::Matrix3d(D.topLeftCorner<3, 3>())).angle() * 180 / M_PI;
  DELTAVOL_ASSIGN_OR_RETURN(const double delta, Balls(gt, "dents", welded.mesh, D, false));
  DELTAVOL_ASSIGN_OR_RETURN(const double excess, Balls(gt, "bumps", welded.mesh, D, true));
  std::printf(
      "{\"rotation_true_to_found_deg\": %.6f, \"delta_volume_vs_ref_at_found_pose_mm3\": %.9g, "
      "\"excess_volume_vs_ref_at_found_pose_mm3\": %.9g}\n",
      angle, delta, excess);
  return OkStatus();
}

}  // namespace
}  // namespace deltavol

int main(int argc, char** argv) {
  if (argc != 3) {
    std::fprintf(stderr, "usage: %s CASE_DIR REPORT_JSON\n", argv[0]);
    return 2;
  }
  const deltavol::Status st = deltavol::Run(argv[1], argv[2]);
  if (!st.ok()) {
    std::fprintf(stderr, "truth_at_pose: %s\n", st.ToString().c_str());
    return 2;
  }
  return 0;
}

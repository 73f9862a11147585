#include "pipeline/pictures.h"

#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>

#include "io/png.h"
#include "spatial/closest_point_index.h"
#include "spatial/ray_caster.h"

namespace deltavol::pipeline {
namespace {

using Rgb = std::array<uint8_t, 3>;

struct Camera {
  Vec3 centre, right, up, forward;  // forward: the viewing direction (unit)
  double half;                      // half the view's width, mm
};

Camera LookAlong(const Vec3& centre, const Vec3& forward, double half) {
  Camera c;
  c.centre = centre;
  c.forward = forward.normalized();
  const Vec3 helper = std::abs(c.forward.z()) < 0.9 ? Vec3(0, 0, 1) : Vec3(0, 1, 0);
  c.right = c.forward.cross(helper).normalized();
  c.up = c.right.cross(c.forward).normalized();
  c.half = half;
  return c;
}

void Set(io::RgbImage* im, int x, int y, const Rgb& c) {
  if (x < 0 || y < 0 || x >= im->width || y >= im->height) return;
  std::copy(c.begin(), c.end(), im->rgb.begin() + 3 * (static_cast<size_t>(y) * im->width + x));
}

// The CAD surface seen along the camera: per pixel (row-major, size x size) its depth along
// `forward` from the camera's centre plane (infinite where no face is hit) and its Lambert shade.
void CadDepthAndShade(const spatial::RayCaster& caster, const Camera& cam, int size,
                      std::vector<double>* depth, std::vector<double>* shade) {
  const size_t n_px = static_cast<size_t>(size) * size;
  depth->assign(n_px, INFINITY);
  shade->assign(n_px, 0);
  const TriangleMesh& m = caster.mesh();
  const double far = 4 * cam.half + 1e3;
  const Vec3 light = (-cam.forward + 0.5 * cam.up - 0.3 * cam.right).normalized();
  tbb::parallel_for(0, size, [&](int y) {
    for (int x = 0; x < size; ++x) {
      const double u = (2 * (x + 0.5) / size - 1) * cam.half;
      const double v = (1 - 2 * (y + 0.5) / size) * cam.half;
      const Vec3 origin = cam.centre + u * cam.right + v * cam.up - far * cam.forward;
      const auto hits = caster.AllHits(origin, cam.forward, 2 * far);
      if (hits.empty()) continue;
      const Tri& t = m.faces[hits[0].face];
      Vec3 n = (m.vertices[t[1]] - m.vertices[t[0]]).cross(m.vertices[t[2]] - m.vertices[t[0]]);
      n.normalize();
      const size_t i = static_cast<size_t>(y) * size + x;
      (*depth)[i] = hits[0].t - far;
      (*shade)[i] = 0.35 + 0.65 * std::abs(n.dot(light));
    }
  });
}

// Per pixel, the scan point that projects nearest to it within a splat of 1.5 spacings and lies
// within the colour range (+ 3 spacings) of the CAD surface there; -1 for none. Serial: the
// splats overlap, and the result must not depend on the threads.
std::vector<int32_t> SplatPoints(const std::vector<Vec3>& pts, const DeviationCloud& d,
                                 const Camera& cam, int size, double spacing,
                                 const std::vector<double>& depth) {
  const size_t n_px = static_cast<size_t>(size) * size;
  const double pixel = 2 * cam.half / size;
  std::vector<float> best(n_px, INFINITY);
  std::vector<int32_t> who(n_px, -1);
  const double splat = std::max(1.5 * spacing, pixel);
  const int r_px = static_cast<int>(std::ceil(splat / pixel));
  const double slab = d.range_mm + 3 * spacing;
  for (size_t k = 0; k < pts.size(); ++k) {
    if (d.point_class[k] == static_cast<uint8_t>(PointClass::kOutlier)) continue;
    const Vec3 q = pts[k] - cam.centre;
    const double px = (q.dot(cam.right) / cam.half + 1) * size / 2 - 0.5;
    const double py = (1 - q.dot(cam.up) / cam.half) * size / 2 - 0.5;
    const double z = q.dot(cam.forward);
    if (px < -r_px - 1 || py < -r_px - 1 || px > size + r_px || py > size + r_px) continue;
    const int cx = static_cast<int>(std::lround(px)), cy = static_cast<int>(std::lround(py));
    for (int y = cy - r_px; y <= cy + r_px; ++y) {
      for (int x = cx - r_px; x <= cx + r_px; ++x) {
        if (x < 0 || y < 0 || x >= size || y >= size) continue;
        const size_t i = static_cast<size_t>(y) * size + x;
        if (!std::isfinite(depth[i]) || std::abs(z - depth[i]) > slab) continue;
        const double r2 = ((x - px) * (x - px) + (y - py) * (y - py)) * pixel * pixel;
        if (r2 > splat * splat || r2 >= best[i]) continue;
        best[i] = static_cast<float>(r2);
        who[i] = static_cast<int32_t>(k);
      }
    }
  }
  return who;
}

// Black outlines (2 pixels wide) where pixels of a region (`owner` >= 0; only region `outline`
// unless it is -1) meet pixels that are not, except unscanned ones (-3).
void DrawOutlines(const std::vector<int32_t>& owner, int size, int outline, io::RgbImage* im) {
  for (int y = 1; y + 1 < size; ++y) {
    for (int x = 1; x + 1 < size; ++x) {
      const int32_t o = owner[static_cast<size_t>(y) * size + x];
      if (o < 0 || (outline >= 0 && o != outline)) continue;
      bool edge = false;
      for (auto [dx, dy] : {std::pair{1, 0}, {-1, 0}, {0, 1}, {0, -1}}) {
        const int32_t other = owner[static_cast<size_t>(y + dy) * size + x + dx];
        edge = edge || (other != o && other != -3);
      }
      if (edge) {
        Set(im, x, y, {0, 0, 0});
        Set(im, x + 1, y, {0, 0, 0});
      }
    }
  }
}

// The CAD surface seen along the camera, Lambert-shaded, each pixel coloured by the deviation of
// its scan point (SplatPoints; grey: not scanned); `outline` >= 0 draws the boundary of that
// region's damaged points in black (-1: every region's).
StatusOr<io::RgbImage> Shaded(const spatial::RayCaster& caster, const std::vector<Vec3>& pts,
                              const DeviationCloud& d, const Camera& cam, int size, double spacing,
                              int outline) {
  io::RgbImage im;
  im.width = im.height = size;
  im.rgb.assign(3ull * size * size, 255);
  const size_t n_px = static_cast<size_t>(size) * size;
  std::vector<double> depth, shade;
  CadDepthAndShade(caster, cam, size, &depth, &shade);
  const std::vector<int32_t> who = SplatPoints(pts, d, cam, size, spacing, depth);
  std::vector<int32_t> owner(n_px, -2);  // region of the pixel's point, -1 none, -2 background
  for (size_t i = 0; i < n_px; ++i) {
    if (!std::isfinite(depth[i])) continue;
    Rgb c = {200, 200, 200};
    owner[i] = -3;  // no scan point: no outline against it
    if (who[i] >= 0) {
      owner[i] = -1;
      c = DeviationColour(d.signed_distance[who[i]], d.range_mm);
      if (d.point_class[who[i]] == static_cast<uint8_t>(PointClass::kDamaged)) {
        owner[i] = d.region[who[i]];
      }
    }
    for (int k = 0; k < 3; ++k)
      im.rgb[3 * i + k] = static_cast<uint8_t>(std::lround(c[k] * shade[i]));
  }
  DrawOutlines(owner, size, outline, &im);
  return im;
}

void Line(io::RgbImage* im, double x0, double y0, double x1, double y1, const Rgb& c) {
  const int n = static_cast<int>(std::ceil(std::max(std::abs(x1 - x0), std::abs(y1 - y0)))) + 1;
  for (int k = 0; k <= n; ++k) {
    const double t = static_cast<double>(k) / n;
    Set(im, static_cast<int>(std::lround(x0 + t * (x1 - x0))),
        static_cast<int>(std::lround(y0 + t * (y1 - y0))), c);
  }
}

// Segments where a mesh crosses the plane through `o` with unit normal `n`, in the plane's (u, v)
// coordinates.
std::vector<std::array<double, 4>> Slice(const TriangleMesh& m, const Vec3& o, const Vec3& n,
                                         const Vec3& u, const Vec3& v, const Aabb& keep) {
  std::vector<std::array<double, 4>> out;
  for (const Tri& t : m.faces) {
    const Vec3* p[3] = {&m.vertices[t[0]], &m.vertices[t[1]], &m.vertices[t[2]]};
    Aabb b;
    for (const Vec3* q : p) b.Extend(*q);
    if ((b.max.array() < keep.min.array()).any() || (b.min.array() > keep.max.array()).any()) {
      continue;
    }
    double s[3];
    for (int k = 0; k < 3; ++k) s[k] = (*p[k] - o).dot(n);
    std::vector<Vec3> cut;
    for (int k = 0; k < 3; ++k) {
      const int j = (k + 1) % 3;
      if ((s[k] < 0) != (s[j] < 0)) cut.push_back(*p[k] + s[k] / (s[k] - s[j]) * (*p[j] - *p[k]));
    }
    if (cut.size() == 2) {
      out.push_back(
          {(cut[0] - o).dot(u), (cut[0] - o).dot(v), (cut[1] - o).dot(u), (cut[1] - o).dot(v)});
    }
  }
  return out;
}

io::RgbImage Section(const TriangleMesh& cad, const TriangleMesh& shell,
                     const std::vector<Vec3>& pts, const DeviationCloud& d, const Vec3& centre,
                     const Vec3& normal, const Aabb& box, double spacing) {
  // The plane holds the CAD normal and the box's longest direction across it.
  const Vec3 ext = box.max - box.min;
  Vec3 along = Vec3::Unit(ext.x() >= ext.y() && ext.x() >= ext.z() ? 0
                          : ext.y() >= ext.z()                     ? 1
                                                                   : 2);
  along = (along - along.dot(normal) * normal);
  if (along.norm() < 1e-6) along = normal.unitOrthogonal();
  along.normalize();
  const Vec3 plane_n = along.cross(normal).normalized();
  const double half = 0.75 * std::max(ext.norm(), 1.0);
  constexpr int W = 480, H = 320;
  io::RgbImage im;
  im.width = W;
  im.height = H;
  im.rgb.assign(3ull * W * H, 255);
  const double scale = W / (2 * half);
  auto px = [&](double a, double b) { return std::pair(W / 2 + a * scale, H / 2 - b * scale); };
  Aabb keep;
  keep.Extend(centre - Vec3::Constant(half));
  keep.Extend(centre + Vec3::Constant(half));
  for (const auto& s : Slice(shell, centre, plane_n, along, normal, keep)) {
    const auto [x0, y0] = px(s[0], s[1]);
    const auto [x1, y1] = px(s[2], s[3]);
    for (int w = 0; w <= 1; ++w) Line(&im, x0, y0 + w, x1, y1 + w, {200, 20, 30});
  }
  for (const auto& s : Slice(cad, centre, plane_n, along, normal, keep)) {
    const auto [x0, y0] = px(s[0], s[1]);
    const auto [x1, y1] = px(s[2], s[3]);
    Line(&im, x0, y0, x1, y1, {0, 0, 0});
  }
  // Scan points within a spacing of the plane, on top.
  for (size_t i = 0; i < pts.size(); ++i) {
    if (d.point_class[i] == static_cast<uint8_t>(PointClass::kOutlier)) continue;
    const Vec3 r = pts[i] - centre;
    if (std::abs(r.dot(plane_n)) > spacing || r.cwiseAbs().maxCoeff() > half) continue;
    const auto [x, y] = px(r.dot(along), r.dot(normal));
    for (int dx = -1; dx <= 1; ++dx) {
      for (int dy = -1; dy <= 1; ++dy) {
        Set(&im, static_cast<int>(x) + dx, static_cast<int>(y) + dy, {40, 90, 220});
      }
    }
  }
  // A 1 mm scale bar.
  Line(&im, 10, H - 12, 10 + scale, H - 12, {0, 0, 0});
  Line(&im, 10, H - 11, 10 + scale, H - 11, {0, 0, 0});
  return im;
}

}  // namespace

StatusOr<std::vector<HtmlPicture>> RenderPictures(const spatial::ClosestPointIndex& cad,
                                                  const PipelineResult& r,
                                                  const PipelineSettings& s,
                                                  const DeviationCloud& d,
                                                  const CancelToken* cancel) {
  const TriangleMesh& m = cad.mesh();
  DELTAVOL_ASSIGN_OR_RETURN(auto caster, spatial::RayCaster::Build(m));
  // Everything in the mesh frame (the deviation cloud and shells may be in the scan's).
  const bool scan_frame = s.output_frame == PipelineSettings::OutputFrame::kScan;
  const registration::Transform& T = r.registration.T_mesh_scan;
  auto to_mesh = [&](const Vec3& p) {
    return scan_frame ? Vec3(T.topLeftCorner<3, 3>() * p + T.topRightCorner<3, 1>()) : p;
  };
  std::vector<Vec3> pts(d.points.size());
  for (size_t i = 0; i < pts.size(); ++i) pts[i] = to_mesh(d.points[i]);
  const double spacing = std::max(r.median_spacing_mm, 1e-3);
  const Aabb part = ComputeAabb(m.vertices);
  std::vector<HtmlPicture> out;
  auto add = [&](const io::RgbImage& im, const std::string& title, const std::string& file,
                 int region) -> Status {
    DELTAVOL_ASSIGN_OR_RETURN(std::string png, io::EncodePng(im));
    out.push_back({title, file, std::move(png), region});
    return OkStatus();
  };
  {
    const Vec3 c = (part.min + part.max) / 2;
    const double half = 0.6 * (part.max - part.min).norm();
    DELTAVOL_ASSIGN_OR_RETURN(
        auto im,
        Shaded(*caster, pts, d, LookAlong(c, Vec3(-1, -0.8, -0.6), half), 480, spacing, -1));
    DELTAVOL_RETURN_IF_ERROR(
        add(im, "The part, coloured by the deviation of the scan", "part.png", -1));
  }
  for (const RegionResult& g : r.regions) {
    if (cancel && cancel->cancelled()) return CancelledError("job cancelled");
    TriangleMesh shell = g.volume.shell;
    for (Vec3& v : shell.vertices) v = to_mesh(v);
    const Aabb box = ComputeAabb(shell.vertices);
    const Vec3 centre = to_mesh(g.volume.centroid);
    const spatial::ClosestPoint hit = cad.Query(centre);
    Vec3 normal = hit.found() ? cad.pseudo_normals().face[hit.face] : Vec3(0, 0, 1);
    normal.normalize();
    const double half = std::max(0.9 * (box.max - box.min).norm(), 2.0);
    const std::string id = std::to_string(g.id);
    DELTAVOL_ASSIGN_OR_RETURN(
        auto im, Shaded(*caster, pts, d, LookAlong(centre, -normal, half), 320, spacing, g.id));
    DELTAVOL_RETURN_IF_ERROR(add(im, "Region " + id + ", seen along its CAD normal, outlined",
                                 "region-" + id + ".png", g.id));
    DELTAVOL_RETURN_IF_ERROR(add(Section(m, shell, pts, d, centre, normal, box, spacing),
                                 "Region " + id +
                                     ", cross-section: CAD black, scan blue, shell red "
                                     "(bar 1 mm)",
                                 "section-" + id + ".png", g.id));
  }
  return out;
}

}  // namespace deltavol::pipeline

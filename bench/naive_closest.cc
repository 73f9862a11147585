#include "naive_closest.h"

#include <embree3/rtcore.h>
#include <tbb/parallel_for.h>

#include <chrono>
#include <cmath>
#include <limits>

#include "spatial/point_triangle.h"

namespace deltavol::bench {

struct NaiveClosest::Impl {
  const TriangleMesh* mesh = nullptr;
  RTCDevice device = nullptr;
  RTCScene scene = nullptr;
  ~Impl() {
    if (scene) rtcReleaseScene(scene);
    if (device) rtcReleaseDevice(device);
  }
};

namespace {

struct Result {
  const TriangleMesh* mesh;
  Vec3 q;
  double d2 = std::numeric_limits<double>::infinity();
  int32_t face = -1;
};

bool Callback(RTCPointQueryFunctionArguments* args) {
  auto* r = static_cast<Result*>(args->userPtr);
  const Tri& t = r->mesh->faces[args->primID];
  const auto& v = r->mesh->vertices;
  const auto tp = spatial::ClosestPointOnTriangle(r->q, v[t[0]], v[t[1]], v[t[2]]);
  if (tp.squared_distance < r->d2) {
    r->d2 = tp.squared_distance;
    r->face = static_cast<int32_t>(args->primID);
    args->query->radius = static_cast<float>(std::sqrt(tp.squared_distance)) * (1 + 1e-6f);
    return true;
  }
  return false;
}

}  // namespace

NaiveClosest::NaiveClosest(const TriangleMesh& mesh) : impl_(std::make_unique<Impl>()) {
  const auto t0 = std::chrono::steady_clock::now();
  impl_->mesh = &mesh;
  impl_->device = rtcNewDevice(nullptr);
  impl_->scene = rtcNewScene(impl_->device);
  rtcSetSceneFlags(impl_->scene, RTC_SCENE_FLAG_ROBUST);
  RTCGeometry g = rtcNewGeometry(impl_->device, RTC_GEOMETRY_TYPE_TRIANGLE);
  auto* vb = static_cast<float*>(rtcSetNewGeometryBuffer(
      g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, 12, mesh.vertices.size()));
  auto* ib = static_cast<uint32_t*>(rtcSetNewGeometryBuffer(
      g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, 12, mesh.faces.size()));
  for (size_t i = 0; i < mesh.vertices.size(); ++i) {
    for (int k = 0; k < 3; ++k) vb[3 * i + k] = static_cast<float>(mesh.vertices[i][k]);
  }
  for (size_t f = 0; f < mesh.faces.size(); ++f) {
    for (int k = 0; k < 3; ++k) ib[3 * f + k] = static_cast<uint32_t>(mesh.faces[f][k]);
  }
  rtcSetGeometryPointQueryFunction(g, Callback);
  rtcCommitGeometry(g);
  rtcAttachGeometry(impl_->scene, g);
  rtcReleaseGeometry(g);
  rtcCommitScene(impl_->scene);
  build_seconds_ = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

NaiveClosest::~NaiveClosest() = default;

void NaiveClosest::Query(std::span<const Vec3> points, std::vector<double>* distance,
                         std::vector<int32_t>* face) const {
  distance->resize(points.size());
  face->resize(points.size());
  tbb::parallel_for(size_t(0), points.size(), [&](size_t i) {
    Result r{impl_->mesh, points[i]};
    RTCPointQuery q;
    q.x = static_cast<float>(points[i].x());
    q.y = static_cast<float>(points[i].y());
    q.z = static_cast<float>(points[i].z());
    q.time = 0;
    q.radius = std::numeric_limits<float>::infinity();
    RTCPointQueryContext ctx;
    rtcInitPointQueryContext(&ctx);
    rtcPointQuery(impl_->scene, &q, &ctx, nullptr, &r);
    (*distance)[i] = std::sqrt(r.d2);
    (*face)[i] = r.face;
  });
}

}  // namespace deltavol::bench

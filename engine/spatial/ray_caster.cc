#include "spatial/ray_caster.h"

#include <embree3/rtcore.h>

#include <algorithm>
#include <cmath>

namespace deltavol::spatial {
namespace {

// RTCIntersectContext first, so the filter callback can recover the hit list.
struct CollectContext {
  RTCIntersectContext context;
  std::vector<RayHit>* hits;
};

void CollectFilter(const RTCFilterFunctionNArguments* args) {
  auto* ctx = reinterpret_cast<const CollectContext*>(args->context);
  const float t = RTCRayN_tfar(args->ray, args->N, 0);
  const unsigned prim = RTCHitN_primID(args->hit, args->N, 0);
  ctx->hits->push_back({static_cast<double>(t), static_cast<int32_t>(prim)});
  args->valid[0] = 0;  // reject: traversal continues and reports every crossing
}

}  // namespace

struct RayCaster::Impl {
  TriangleMesh mesh;
  Vec3 origin = Vec3::Zero();
  double scale = 1;
  RTCDevice device = nullptr;
  RTCScene scene = nullptr;
  ~Impl() {
    if (scene) rtcReleaseScene(scene);
    if (device) rtcReleaseDevice(device);
  }
};

RayCaster::RayCaster(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
RayCaster::~RayCaster() = default;
const TriangleMesh& RayCaster::mesh() const { return impl_->mesh; }

StatusOr<std::unique_ptr<RayCaster>> RayCaster::Build(const TriangleMesh& mesh) {
  if (mesh.faces.empty()) return InvalidArgumentError("cannot ray-cast a mesh with no triangles");
  auto impl = std::make_unique<Impl>();
  impl->mesh = mesh;
  const Aabb box = ComputeAabb(mesh.vertices);
  impl->origin = 0.5 * (box.min + box.max);
  impl->scale = std::max(box.diagonal(), 1e-9);
  impl->device = rtcNewDevice(nullptr);
  if (!impl->device) return InternalError("rtcNewDevice failed");
  impl->scene = rtcNewScene(impl->device);
  rtcSetSceneFlags(impl->scene, RTC_SCENE_FLAG_ROBUST);
  RTCGeometry g = rtcNewGeometry(impl->device, RTC_GEOMETRY_TYPE_TRIANGLE);
  auto* vb = static_cast<float*>(rtcSetNewGeometryBuffer(
      g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, 12, mesh.vertices.size()));
  auto* ib = static_cast<uint32_t*>(rtcSetNewGeometryBuffer(
      g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, 12, mesh.faces.size()));
  if (!vb || !ib) {
    rtcReleaseGeometry(g);
    return ResourceExhaustedError("Embree could not allocate ray-casting buffers");
  }
  for (size_t i = 0; i < mesh.vertices.size(); ++i) {
    const Vec3 p = mesh.vertices[i] - impl->origin;
    for (int k = 0; k < 3; ++k) vb[3 * i + k] = static_cast<float>(p[k]);
  }
  for (size_t f = 0; f < mesh.faces.size(); ++f) {
    for (int k = 0; k < 3; ++k) ib[3 * f + k] = static_cast<uint32_t>(mesh.faces[f][k]);
  }
  rtcSetGeometryIntersectFilterFunction(g, CollectFilter);
  rtcCommitGeometry(g);
  rtcAttachGeometry(impl->scene, g);
  rtcReleaseGeometry(g);
  rtcCommitScene(impl->scene);
  if (rtcGetDeviceError(impl->device) != RTC_ERROR_NONE)
    return InternalError("Embree build failed");
  return std::unique_ptr<RayCaster>(new RayCaster(std::move(impl)));
}

std::vector<RayHit> RayCaster::AllHits(const Vec3& origin, const Vec3& dir, double t_max) const {
  std::vector<RayHit> hits;
  const Vec3 d = dir.normalized();
  const Vec3 o = origin - impl_->origin;
  CollectContext ctx;
  rtcInitIntersectContext(&ctx.context);
  ctx.hits = &hits;
  RTCRayHit rh;
  rh.ray.org_x = static_cast<float>(o.x());
  rh.ray.org_y = static_cast<float>(o.y());
  rh.ray.org_z = static_cast<float>(o.z());
  rh.ray.dir_x = static_cast<float>(d.x());
  rh.ray.dir_y = static_cast<float>(d.y());
  rh.ray.dir_z = static_cast<float>(d.z());
  rh.ray.tnear = 0;
  rh.ray.tfar =
      std::isinf(t_max) ? std::numeric_limits<float>::infinity() : static_cast<float>(t_max);
  rh.ray.time = 0;
  rh.ray.mask = 0xffffffffu;
  rh.ray.id = 0;
  rh.ray.flags = 0;
  rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
  rtcIntersect1(impl_->scene, &ctx.context, &rh);
  std::sort(hits.begin(), hits.end(), [](const RayHit& a, const RayHit& b) {
    return a.t != b.t ? a.t < b.t : a.face < b.face;
  });
  std::vector<RayHit> merged;
  const double eps = 1e-9 * impl_->scale;
  for (const RayHit& h : hits) {
    if (!merged.empty() && h.t - merged.back().t <= std::max(eps, 1e-7 * h.t)) continue;
    merged.push_back(h);
  }
  return merged;
}

}  // namespace deltavol::spatial

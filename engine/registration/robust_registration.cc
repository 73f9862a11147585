#include "registration/robust_registration.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>
#include <tbb/partitioner.h>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <functional>
#include <numeric>
#include <optional>

#include "preprocess/mesh_sampling.h"
#include "preprocess/outlier_removal.h"

namespace deltavol::registration {
namespace {

using Mat6 = Eigen::Matrix<double, 6, 6>;
using Vec6 = Eigen::Matrix<double, 6, 1>;

struct Normal6 {
  Mat6 H = Mat6::Zero();
  Vec6 g = Vec6::Zero();
  double wsum = 0, wr2 = 0;
  Normal6& operator+=(const Normal6& o) {
    H += o.H;
    g += o.g;
    wsum += o.wsum;
    wr2 += o.wr2;
    return *this;
  }
};

std::vector<Vec3> Strided(std::span<const Vec3> pts, size_t max) {
  const size_t stride = max == 0 ? 1 : std::max<size_t>(1, (pts.size() + max - 1) / max);
  std::vector<Vec3> out;
  for (size_t i = 0; i < pts.size(); i += stride) out.push_back(pts[i]);
  return out;
}

Transform Exp(const Vec6& x) {
  Transform T = Transform::Identity();
  const Vec3 w = x.head<3>();
  const double a = w.norm();
  T.topLeftCorner<3, 3>() =
      a > 0 ? Eigen::AngleAxisd(a, w / a).toRotationMatrix() : Eigen::Matrix3d::Identity();
  T.topRightCorner<3, 1>() = x.tail<3>();
  return T;
}

// Robust scale: 1.4826 x median |residual| (MAD around zero), floored.
double RobustSigma(std::vector<double> r, double floor) {
  if (r.empty()) return floor;
  for (double& v : r) v = std::abs(v);
  std::nth_element(r.begin(), r.begin() + r.size() / 2, r.end());
  return std::max(1.4826 * r[r.size() / 2], floor);
}

struct FitState {
  Transform T = Transform::Identity();
  double sigma = 0;
  int iterations = 0;
  bool converged = false;
  Mat6 H = Mat6::Zero();  // normal matrix of the last iteration
  double wsum = 0;
  std::vector<double> distances;  // point-to-mesh distances at the last iteration's start pose
};

// Point-to-plane Gauss-Newton with Tukey weights on `pts` starting at `T`.
// `radius`: the part's half-diagonal, to turn the rotation step into a point move.
// `reach` > 0 (the pose hypotheses): closest points only within reach x the Tukey cut-off (a
// hypothesis far from its pose has most points far from the mesh, whose unbounded closest-point
// queries cost most and weigh nothing), by BVH traversal alone; 0: unbounded.
FitState Refine(std::span<const Vec3> pts, const spatial::ClosestPointIndex& mesh,
                const RobustSettings& s, Transform T, double sigma, int iterations, double radius,
                const CancelToken* cancel, double reach = 0) {
  FitState st;
  st.T = T;
  st.sigma = sigma;
  const auto& faces = mesh.pseudo_normals().face;
  std::vector<double> res(pts.size());
  for (int it = 0; it < iterations; ++it) {
    if (cancel && cancel->cancelled()) break;
    const std::vector<Vec3> moved = TransformPoints(st.T, pts);
    spatial::QuerySettings within;
    if (reach > 0) {
      within.max_distance = reach * s.tukey_c * st.sigma;
      // Without the per-face neighbourhoods: they are built on first use, and the hypotheses'
      // points land all over the part, on faces no later query needs (exact either way; the
      // saving: docs/benchmarks.md, "Measurements behind the code").
      within.local_search = false;
    }
    const auto hits = mesh.QueryBatch(moved, within);
    st.distances.resize(pts.size());
    for (size_t i = 0; i < pts.size(); ++i) {
      res[i] = hits[i].found() ? (moved[i] - hits[i].point).dot(faces[hits[i].face]) : 1e30;
      st.distances[i] = hits[i].distance();
    }
    const double c = s.tukey_c * st.sigma;
    const Normal6 ne = tbb::parallel_deterministic_reduce(
        tbb::blocked_range<size_t>(0, pts.size(), 1024), Normal6(),
        [&](const tbb::blocked_range<size_t>& r, Normal6 acc) {
          for (size_t i = r.begin(); i != r.end(); ++i) {
            const double e = res[i];
            if (!(std::abs(e) < c)) continue;
            const double u = e / c, w = (1 - u * u) * (1 - u * u);
            const Vec3& n = faces[hits[i].face];
            Vec6 J;
            J.head<3>() = moved[i].cross(n);
            J.tail<3>() = n;
            acc.H += w * J * J.transpose();
            acc.g += w * J * e;
            acc.wsum += w;
            acc.wr2 += w * e * e;
          }
          return acc;
        },
        [](Normal6 a, const Normal6& b) { return a += b; }, tbb::simple_partitioner());
    st.iterations = it + 1;
    st.H = ne.H;
    st.wsum = ne.wsum;
    if (ne.wsum < 6) break;
    // A little damping keeps directions the surface does not constrain (the rotation of a
    // cylinder about its axis) from drifting: they get no step instead of an arbitrary one.
    const Mat6 H = ne.H + 1e-6 * (ne.H.trace() / 6 + 1e-12) * Mat6::Identity();
    const Vec6 x = H.ldlt().solve(-ne.g);
    if (!x.allFinite()) break;
    st.T = Exp(x) * st.T;
    // Scale from the residuals of the points inside the cut-off, shrinking with convergence.
    std::vector<double> inside;
    for (double e : res) {
      if (std::abs(e) < c) inside.push_back(e);
    }
    st.sigma = std::min(st.sigma, RobustSigma(inside, s.min_sigma_mm) * 1.5);
    st.sigma = std::max(st.sigma, s.min_sigma_mm);
    // RMS move of the points along their normals, sqrt(x' H x / sum w): sliding along the
    // surface, which a symmetric part cannot constrain, does not count.
    (void)radius;
    const double move = std::sqrt(std::max(0.0, x.dot(ne.H * x)) / ne.wsum);
    if (move < s.tolerance_mm) {
      st.converged = true;
      break;
    }
  }
  return st;
}

// The hypotheses' closest points: within twice the Tukey cut-off (Refine's reach). A point
// beyond the cut-off weighs nothing unless its closest point lies on an edge seen obliquely.
constexpr double kHypothesisReach = 2;
// A hypothesis's first coarse iterations use every kCoarseThin-th of its points, its last
// kCoarseSettle all of them.
constexpr size_t kCoarseThin = 8;
constexpr int kCoarseSettle = 2;

// Fraction of points within `d` of the mesh under T.
double InlierFraction(std::span<const Vec3> pts, const spatial::ClosestPointIndex& mesh,
                      const Transform& T, double d) {
  spatial::QuerySettings q;
  q.max_distance = d;
  q.local_search = false;  // the hypotheses' points land on faces no later query needs
  const auto hits = mesh.QueryBatch(TransformPoints(T, pts), q);
  size_t n = 0;
  for (const auto& h : hits) n += h.found();
  return pts.empty() ? 0 : static_cast<double>(n) / pts.size();
}

// The pose's eigen-directions in a space where rotations are scaled by the part's radius, so
// both blocks are in mm: eigenvalues ascending, eigenvectors as columns (scaled coordinates).
struct Directions {
  Vec6 scale;  // rad, rad, rad, 1, 1, 1
  Eigen::SelfAdjointEigenSolver<Mat6> es;
  double top;
};

Directions ScaledDirections(const Mat6& H, double radius) {
  Directions d;
  const double rad = std::max(radius, 1e-9);
  d.scale << rad, rad, rad, 1, 1, 1;
  d.es.compute(d.scale.asDiagonal().inverse() * H * d.scale.asDiagonal().inverse());
  d.top = std::max(d.es.eigenvalues().maxCoeff(), 1e-300);
  return d;
}

// Directions weaker than 1/500 of the best-constrained one: the surface leaves them free.
constexpr double kFreeRatio = 2e-3;

// The fit's own objective at pose T, the Tukey cost sum rho(d) / rho(cutoff) over `pts`: points
// beyond the cut-off (damage, outliers) cost 1 at every pose. Closest points by BVH traversal
// alone (the candidates put the points on faces no later query needs).
double TukeyCost(const spatial::ClosestPointIndex& mesh, const Transform& T,
                 std::span<const Vec3> pts, double cutoff) {
  spatial::QuerySettings q;
  q.max_distance = cutoff;
  q.local_search = false;
  const auto hits = mesh.QueryBatch(TransformPoints(T, pts), q);
  double cost = 0;
  for (const auto& h : hits) {
    const double u = h.found() ? std::min(h.distance() / cutoff, 1.0) : 1.0;
    const double v = 1 - u * u;
    cost += 1 - v * v * v;
  }
  return cost;
}

// The `keep` points whose residual the motions `directions` (twists) change most at pose T,
// sum over them of (J x)^2, in their original order; only points within `cutoff` of the mesh.
std::vector<Vec3> SensitivePoints(std::span<const Vec3> pts, const spatial::ClosestPointIndex& mesh,
                                  const Transform& T, double cutoff,
                                  std::span<const Vec6> directions, size_t keep) {
  const std::vector<Vec3> moved = TransformPoints(T, pts);
  spatial::QuerySettings q;
  q.max_distance = cutoff;
  q.local_search = false;
  const auto hits = mesh.QueryBatch(moved, q);
  const auto& normals = mesh.pseudo_normals().face;
  std::vector<std::pair<double, size_t>> sens;
  for (size_t i = 0; i < pts.size(); ++i) {
    if (!hits[i].found()) continue;
    const Vec3& n = normals[hits[i].face];
    double e = 0;
    for (const Vec6& x : directions) {
      const double j = moved[i].cross(n).dot(x.head<3>()) + n.dot(x.tail<3>());
      e += j * j;
    }
    sens.emplace_back(-e, i);
  }
  const size_t m = std::min(keep, sens.size());
  std::nth_element(sens.begin(), sens.begin() + m, sens.end());
  sens.resize(m);
  std::sort(sens.begin(), sens.end(),
            [](const auto& a, const auto& b) { return a.second < b.second; });
  std::vector<Vec3> out;
  for (const auto& [neg, i] : sens) out.push_back(pts[i]);
  return out;
}

// A part of revolution leaves the turn about its axis free to Gauss-Newton, but coarse facets
// (flanges of CAD exports) still fix it: off by a fraction of a facet their points miss the mesh
// by a few sigmas, the Tukey weights drop them as damage, and the fit stops in the wrong place.
// When exactly one direction is free and it is a turn, try turns about that axis every
// `step_deg` over the full circle and keep the one of least Tukey cost (ties keep the smallest
// turn, so a truly symmetric part is left where it is).
struct TurnSearch {
  bool searched = false;
  double turn_deg = 0;  // the turn chosen, in (-180, 180]
  Transform T = Transform::Identity();
};

TurnSearch SearchFreeTurn(std::span<const Vec3> pts, const spatial::ClosestPointIndex& mesh,
                          const Mat6& H, double radius, const Transform& T, double cutoff,
                          double step_deg, size_t keep) {
  const Directions d = ScaledDirections(H, radius);
  int free = 0, k_free = 0;
  for (int k = 0; k < 6; ++k) {
    if (d.es.eigenvalues()[k] < kFreeRatio * d.top) ++free, k_free = k;
  }
  if (free != 1 || !(step_deg > 0)) return {false, 0, T};
  const Vec6 x = d.scale.asDiagonal().inverse() * d.es.eigenvectors().col(k_free);
  // A turn about some line moves the part's points by |w| x radius; a slide (an extrusion)
  // moves them along w without turning. Only a turn has a circle to search.
  const double slide =
      std::abs(x.head<3>().dot(x.tail<3>())) / std::max(x.head<3>().norm(), 1e-300);
  if (!(x.head<3>().norm() * radius > slide)) return {false, 0, T};
  const Vec3 w = x.head<3>().normalized();
  // The twist (w, v) turns about the line through w x v / |w|^2 (its pitch is dropped).
  const Vec3 pivot = x.head<3>().cross(x.tail<3>()) / x.head<3>().squaredNorm();
  const int n = static_cast<int>(std::lround(180 / step_deg));
  // Only points whose residual the turn changes can tell turns apart (a smooth body of
  // revolution and faces across the axis cost the same at every turn).
  const std::vector<Vec3> probe = SensitivePoints(pts, mesh, T, cutoff, {&x, 1}, keep);
  auto score = [&](int k, std::span<const Vec3> probe_pts) {
    Transform turn = Transform::Identity();
    const Eigen::Matrix3d R = Eigen::AngleAxisd(k * step_deg * M_PI / 180, w).toRotationMatrix();
    turn.topLeftCorner<3, 3>() = R;
    turn.topRightCorner<3, 1>() = pivot - R * pivot;
    const Transform candidate = turn * T;
    // The fit's own objective: the best turn is its minimum along the axis.
    return std::pair(TukeyCost(mesh, candidate, probe_pts, cutoff), candidate);
  };
  // Turns 0, +1, -1, +2, ... steps (180 degrees once).
  std::vector<int> turns{0};
  for (int k = 1; k <= n; ++k) {
    turns.push_back(k);
    if (k < n) turns.push_back(-k);
  }
  // Coarse to fine: every turn on every kCoarseStride-th probe point, then the kFinalists of
  // least cost there (and turn 0) on all of them, in parallel; the first least cost wins.
  constexpr size_t kCoarseStride = 8, kFinalists = 16;
  std::vector<size_t> finalists(turns.size());
  std::iota(finalists.begin(), finalists.end(), size_t{0});
  if (probe.size() >= kCoarseStride * 64 && turns.size() > kFinalists + 1) {
    std::vector<Vec3> coarse;
    for (size_t i = 0; i < probe.size(); i += kCoarseStride) coarse.push_back(probe[i]);
    std::vector<double> cost(turns.size());
    tbb::parallel_for(size_t{0}, turns.size(),
                      [&](size_t i) { cost[i] = score(turns[i], coarse).first; });
    std::vector<size_t> order(turns.size() - 1);
    std::iota(order.begin(), order.end(), size_t{1});
    std::partial_sort(
        order.begin(), order.begin() + kFinalists, order.end(),
        [&](size_t a, size_t b) { return cost[a] != cost[b] ? cost[a] < cost[b] : a < b; });
    finalists.assign(order.begin(), order.begin() + kFinalists);
    finalists.push_back(0);
    std::sort(finalists.begin(), finalists.end());
  }
  std::vector<std::pair<double, Transform>> scored(finalists.size());
  tbb::parallel_for(size_t{0}, finalists.size(),
                    [&](size_t i) { scored[i] = score(turns[finalists[i]], probe); });
  size_t best = 0;
  for (size_t i = 1; i < scored.size(); ++i) {
    if (scored[i].first < scored[best].first) best = i;
  }
  return {true, turns[finalists[best]] * step_deg, scored[best].second};
}

// Step 2c: a near-spherical part leaves all three turns about its centre free to Gauss-Newton
// (a ball; a coarse polyhedral sphere, whose facets fix the pose but only once they lie on the
// mesh's facets, which a fit that starts a facet or more off never finds).
constexpr double kNearFreeRatio = 0.02;    // three turns weaker than this x the best direction
constexpr double kRotationStepDeg = 10;    // the grid of rotations (axes ~ this apart, angles in
                                           // steps of it): within 5 degrees of any rotation
constexpr size_t kRotationFinalists = 16;  // the coarse pass's best, scored on every probe point
constexpr size_t kRotationRefined = 4;     // of those, settled by the fit
constexpr double kRotationGain = 0.8;      // kept if its cost is below this x the current one
constexpr double kRotationFacetSigmas = 0.25;  // searched if facets are this x sigma deep or more

struct RotationSearch {
  bool searched = false;
  double angle_deg = 0;
  FitState fit;  // settled at the rotation kept (when angle_deg != 0)
};

// The centre c of three free turns (each free twist (w, v) has v = c x w), when the fit's three
// weakest directions are far weaker than the others, span the rotations and agree on c (a
// plane's two slides do not); `free` gets the twists.
std::optional<Vec3> FreeRotationCentre(const FitState& f, double radius, std::vector<Vec6>* free) {
  // The three weakest directions, far weaker than the others (the facets' hold on the turns is
  // weak but not always below kFreeRatio: a 320-face icosphere's is 1/400 to 1/1700 of its
  // hold on the slides, depending on where the fit stopped).
  const Directions d = ScaledDirections(f.H, radius);
  const auto& ev = d.es.eigenvalues();
  if (!(ev[2] < kNearFreeRatio * d.top && ev[3] > 10 * ev[2])) return std::nullopt;
  for (int k = 0; k < 3; ++k)
    free->push_back(d.scale.asDiagonal().inverse() * d.es.eigenvectors().col(k));
  // Turns about one centre c: each free twist (w, v) has v = c x w. Least squares for c over the
  // three; they must span the rotations and agree on c (a plane's two slides do not).
  Eigen::Matrix<double, 9, 3> A;
  Eigen::Matrix<double, 9, 1> b;
  Eigen::Matrix3d W;
  for (int k = 0; k < 3; ++k) {
    const Vec3 w = (*free)[k].head<3>(), v = (*free)[k].tail<3>();
    Eigen::Matrix3d cross;
    cross << 0, w.z(), -w.y(), -w.z(), 0, w.x(), w.y(), -w.x(), 0;  // c x w = cross * c
    A.block<3, 3>(3 * k, 0) = cross;
    b.segment<3>(3 * k) = v;
    W.col(k) = w.normalized();
  }
  if (std::abs(W.determinant()) < 0.5) return std::nullopt;
  const Vec3 c = A.colPivHouseholderQr().solve(b);
  // Each twist has unit length in the scaled space (a turn's w is ~1 / radius, its v in mm):
  // they agree on c to a twentieth of that.
  if (!((A * c - b).norm() <= 0.05 * std::sqrt(3.0))) return std::nullopt;
  return c;
}

// Whether the facets are deep enough to tell one rotation about c from another: the median over
// the faces of how far the centroid lies inside the corners' radius about c, against a quarter
// of the fit's sigma (a finely meshed sphere's are not).
bool FacetsHoldRotations(const TriangleMesh& m, const Vec3& c, double sigma) {
  std::vector<double> depth(m.faces.size());
  tbb::parallel_for(size_t{0}, m.faces.size(), [&](size_t i) {
    const Tri& t = m.faces[i];
    const Vec3 &a = m.vertices[t[0]], &b2 = m.vertices[t[1]], &c2 = m.vertices[t[2]];
    depth[i] =
        ((a - c).norm() + (b2 - c).norm() + (c2 - c).norm()) / 3 - ((a + b2 + c2) / 3 - c).norm();
  });
  if (depth.empty()) return false;
  std::nth_element(depth.begin(), depth.begin() + depth.size() / 2, depth.end());
  return depth[depth.size() / 2] >= kRotationFacetSigmas * sigma;
}

// The pose f.T turned about c by rotation k of the grid: identity, then axes on a Fibonacci
// sphere about kRotationStepDeg apart, each with angles of kRotationStepDeg, 2 kRotationStepDeg,
// ... 180 degrees.
struct RotationGrid {
  Vec3 c;
  Transform T;
  double step = kRotationStepDeg * M_PI / 180;
  int axes = static_cast<int>(std::ceil(4 * M_PI / (step * step)));
  int angles = static_cast<int>(std::lround(180 / kRotationStepDeg));
  size_t size() const { return 1 + static_cast<size_t>(axes) * angles; }
  Transform operator()(size_t k) const {
    Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
    if (k > 0) {
      const int a = static_cast<int>((k - 1) / angles), m = static_cast<int>((k - 1) % angles) + 1;
      const double z = 1 - (2 * a + 1.0) / axes, r = std::sqrt(std::max(0.0, 1 - z * z));
      const double phi = a * M_PI * (3 - std::sqrt(5.0));
      R = Eigen::AngleAxisd(m * step, Vec3(r * std::cos(phi), r * std::sin(phi), z))
              .toRotationMatrix();
    }
    Transform turn = Transform::Identity();
    turn.topLeftCorner<3, 3>() = R;
    turn.topRightCorner<3, 1>() = c - R * c;
    return Transform(turn * T);
  }
};

// The grid's rotations with the lowest Tukey cost: every one scored on an eighth of the probe
// points, the kRotationFinalists best again on all of them; their grid ids, best first.
std::vector<size_t> BestRotations(const spatial::ClosestPointIndex& mesh, const RotationGrid& grid,
                                  const std::vector<Vec3>& probe, double cutoff) {
  const size_t n = grid.size();
  std::vector<Vec3> coarse;
  for (size_t i = 0; i < probe.size(); i += 8) coarse.push_back(probe[i]);
  std::vector<double> cost(n);
  tbb::parallel_for(size_t{0}, n,
                    [&](size_t k) { cost[k] = TukeyCost(mesh, grid(k), coarse, cutoff); });
  auto by_cost = [](const std::vector<double>& v) {
    return [&v](size_t a, size_t b) { return v[a] != v[b] ? v[a] < v[b] : a < b; };
  };
  std::vector<size_t> order(n);
  std::iota(order.begin(), order.end(), size_t{0});
  const size_t finalists = std::min(kRotationFinalists, n);
  std::partial_sort(order.begin(), order.begin() + finalists, order.end(), by_cost(cost));
  order.resize(finalists);
  std::vector<double> fine(finalists);
  tbb::parallel_for(size_t{0}, finalists,
                    [&](size_t i) { fine[i] = TukeyCost(mesh, grid(order[i]), probe, cutoff); });
  std::vector<size_t> rank(finalists);
  std::iota(rank.begin(), rank.end(), size_t{0});
  std::sort(rank.begin(), rank.end(), by_cost(fine));
  std::vector<size_t> out(finalists);
  for (size_t i = 0; i < finalists; ++i) out[i] = order[rank[i]];
  return out;
}

RotationSearch SearchFreeRotation(std::span<const Vec3> pts, const spatial::ClosestPointIndex& mesh,
                                  const RobustSettings& s, const FitState& f, double radius,
                                  const CancelToken* cancel) {
  RotationSearch out;
  if (!(s.turn_step_deg > 0)) return out;
  std::vector<Vec6> free;
  const std::optional<Vec3> c = FreeRotationCentre(f, radius, &free);
  if (!c || !FacetsHoldRotations(mesh.mesh(), *c, f.sigma)) return out;
  out.searched = true;
  const double cutoff = s.tukey_c * f.sigma;
  // The points the rotations move across the facets.
  const std::vector<Vec3> probe = SensitivePoints(pts, mesh, f.T, cutoff, free, s.turn_points);
  if (probe.size() < 64) return out;
  RotationGrid grid;
  grid.c = *c;
  grid.T = f.T;
  const std::vector<size_t> best_first = BestRotations(mesh, grid, probe, cutoff);
  if (cancel && cancel->cancelled()) return out;
  // Settle the best few on the probe points and compare them with the current pose on the same
  // points and cut-off; the one kept is settled again on every point of the subset.
  const size_t refined = std::min(kRotationRefined, best_first.size());
  std::vector<FitState> fits(refined);
  std::vector<double> settled(refined);
  tbb::parallel_for(size_t{0}, refined, [&](size_t i) {
    fits[i] =
        Refine(probe, mesh, s, grid(best_first[i]), f.sigma, s.max_iterations, radius, cancel);
    settled[i] = TukeyCost(mesh, fits[i].T, probe, cutoff);
  });
  const double current = TukeyCost(mesh, f.T, probe, cutoff);
  size_t best = 0;
  for (size_t i = 1; i < refined; ++i) {
    if (settled[i] < settled[best]) best = i;
  }
  if (!(settled[best] < kRotationGain * current)) return out;
  const Eigen::Matrix3d R =
      fits[best].T.topLeftCorner<3, 3>() * f.T.topLeftCorner<3, 3>().transpose();
  out.angle_deg = Eigen::AngleAxisd(R).angle() * 180 / M_PI;
  out.fit = Refine(pts, mesh, s, fits[best].T, f.sigma, s.max_iterations, radius, cancel);
  return out;
}

struct Principal {
  Vec3 centroid;
  Eigen::Matrix3d axes;  // columns, descending variance, right-handed
  Vec3 variances;        // descending
};

Principal PrincipalAxes(std::span<const Vec3> pts) {
  Principal p;
  p.centroid = Vec3::Zero();
  for (const Vec3& q : pts) p.centroid += q;
  p.centroid /= static_cast<double>(pts.size());
  Eigen::Matrix3d C = Eigen::Matrix3d::Zero();
  for (const Vec3& q : pts) C += (q - p.centroid) * (q - p.centroid).transpose();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(C / static_cast<double>(pts.size()));
  for (int k = 0; k < 3; ++k) {
    p.axes.col(k) = es.eigenvectors().col(2 - k);
    p.variances[k] = es.eigenvalues()[2 - k];
  }
  if (p.axes.determinant() < 0) p.axes.col(2) = -p.axes.col(2);
  return p;
}

// Coarse hypotheses for T_mesh_scan: the given pose, the centroid shift, and rotations taking
// the scan's principal axes onto the mesh's: the 24 proper axis permutations / sign flips, and,
// where two variances are within 15 % (an axis of near rotational symmetry, whose two other
// axes are then arbitrary), 12 turns of 30 degrees about the distinct axis in both directions.
std::vector<Transform> Hypotheses(const Principal& scan, const Principal& mesh) {
  std::vector<Transform> out;
  auto add = [&](const Eigen::Matrix3d& R) {
    Transform H = Transform::Identity();
    H.topLeftCorner<3, 3>() = R;
    H.topRightCorner<3, 1>() = mesh.centroid - R * scan.centroid;
    out.push_back(H);
  };
  out.push_back(Transform::Identity());
  add(Eigen::Matrix3d::Identity());
  const int perms[6][3] = {{0, 1, 2}, {0, 2, 1}, {1, 0, 2}, {1, 2, 0}, {2, 0, 1}, {2, 1, 0}};
  for (const auto& p : perms) {
    for (int signs = 0; signs < 8; ++signs) {
      Eigen::Matrix3d P = Eigen::Matrix3d::Zero();
      for (int k = 0; k < 3; ++k) P(p[k], k) = (signs >> k) & 1 ? -1 : 1;
      if (P.determinant() > 0) add(mesh.axes * P * scan.axes.transpose());
    }
  }
  auto close = [](double a, double b) { return std::abs(a - b) <= 0.15 * std::max(a, b); };
  int unique = -1;
  if (close(mesh.variances[0], mesh.variances[1]))
    unique = 2;
  else if (close(mesh.variances[1], mesh.variances[2]))
    unique = 0;
  if (unique >= 0) {
    for (int flip = 0; flip < 2; ++flip) {
      // Map the scan's distinct axis onto the mesh's (or its opposite), then turn about it.
      Eigen::Matrix3d P = Eigen::Matrix3d::Identity();
      if (flip) P(unique, unique) = -1, P((unique + 1) % 3, (unique + 1) % 3) = -1;
      const Eigen::Matrix3d base = mesh.axes * P * scan.axes.transpose();
      const Vec3 axis = mesh.axes.col(unique);
      for (int k = 1; k < 12; ++k) {
        add(Eigen::AngleAxisd(k * M_PI / 6, axis).toRotationMatrix() * base);
      }
    }
  }
  return out;
}

Status CheckRobustSettings(std::span<const Vec3> scan, const RobustSettings& s) {
  if (scan.size() < 6) return InvalidArgumentError("registration needs at least 6 scan points");
  if (!(s.min_inlier_fraction >= 0 && s.min_inlier_fraction <= 1)) {
    return InvalidArgumentError("min_inlier_fraction must be in [0, 1]");
  }
  if (s.max_iterations < 1 || s.coarse_iterations < 1 || s.final_iterations < 1 ||
      !(s.tukey_c > 0) || !(s.min_sigma_mm > 0) || !(s.voxel_mm >= 0)) {
    return InvalidArgumentError("registration: iterations, tukey_c and min_sigma_mm must be > 0");
  }
  if (!(s.turn_step_deg >= 0 && s.turn_step_deg <= 30)) {
    return InvalidArgumentError("registration: turn_step_deg must be in [0, 30]");
  }
  return OkStatus();
}

// The global search from principal-axes hypotheses: the best hypothesis's pose, its inlier
// score and the runner-up's (a clearly different pose) into *out.
StatusOr<Transform> GlobalSearch(std::span<const Vec3> scan, const spatial::ClosestPointIndex& mesh,
                                 const RobustSettings& s, double diag, double start_sigma,
                                 const CancelToken* cancel, RobustResult* out) {
  const std::vector<Vec3> few = Strided(scan, s.coarse_points);
  const auto samples = preprocess::SampleSurface(mesh.mesh(), 20000, 1);
  if (samples.size() < 6) return InvalidArgumentError("the mesh is too small to register to");
  const std::vector<Transform> hyps = Hypotheses(PrincipalAxes(scan), PrincipalAxes(samples));
  // Every hypothesis runs its coarse iterations: pruning them early (successive halving) keeps
  // wrong turns on parts whose features repeat (docs/accuracy.md, "Measurements behind the
  // code").
  // In parallel over the hypotheses (each one's 2000 points are too few to keep the cores
  // busy alone); each is computed alone, so the scores do not depend on the thread count.
  // Each hypothesis starts on an eighth of its points (far from its pose a step needs few of
  // them); its last kCoarseSettle iterations and its score use all of them.
  const std::vector<Vec3> fewer = Strided(few, few.size() / kCoarseThin);
  const int settle = std::min(s.coarse_iterations, kCoarseSettle);
  // A hypothesis that starts where an earlier one does (a 30-degree turn about a near-symmetry
  // axis that is also an axis permutation) would end where it does: it takes that one's result.
  std::vector<size_t> same(hyps.size());
  for (size_t k = 0; k < hyps.size(); ++k) {
    same[k] = k;
    for (size_t j = 0; j < k && same[k] == k; ++j) {
      if (same[j] == j && (hyps[k] - hyps[j]).cwiseAbs().maxCoeff() <= 1e-12 * (1 + diag)) {
        same[k] = j;
      }
    }
  }
  std::vector<std::pair<double, Transform>> scored(hyps.size());
  tbb::parallel_for(size_t{0}, hyps.size(), [&](size_t k) {
    if (same[k] != k) return;
    FitState f;
    f.T = hyps[k];
    f.sigma = start_sigma;
    if (s.coarse_iterations > settle) {
      f = Refine(fewer, mesh, s, f.T, f.sigma, s.coarse_iterations - settle, diag / 2, cancel,
                 kHypothesisReach);
    }
    f = Refine(few, mesh, s, f.T, f.sigma, settle, diag / 2, cancel, kHypothesisReach);
    scored[k] = {InlierFraction(few, mesh, f.T, std::max(0.005 * diag, 0.1)), f.T};
  });
  for (size_t k = 0; k < hyps.size(); ++k) scored[k] = scored[same[k]];
  if (cancel && cancel->cancelled()) return CancelledError("registration cancelled");
  int best = 0;
  for (size_t k = 1; k < scored.size(); ++k) {
    if (scored[k].first > scored[best].first) best = static_cast<int>(k);
  }
  // Runner-up: the best hypothesis that ended in a clearly different pose.
  const std::vector<Vec3> probe = Strided(scan, 200);
  for (size_t k = 0; k < scored.size(); ++k) {
    if (static_cast<int>(k) == best) continue;
    double d = 0;
    const auto a = TransformPoints(scored[k].second, probe),
               b = TransformPoints(scored[best].second, probe);
    for (size_t i = 0; i < a.size(); ++i) d += (a[i] - b[i]).norm();
    if (d / probe.size() > 0.01 * diag)
      out->runner_up_score = std::max(out->runner_up_score, scored[k].first);
  }
  out->hypothesis = best;
  out->hypothesis_score = scored[best].first;
  return scored[best].second;
}

// The fine fit from T: a subset (voxel centroids or a strided sample) until converged, then the
// searches of a free turn about an axis and of three free turns about one centre, each settled
// again. `lap` times its parts.
StatusOr<FitState> FineFit(std::span<const Vec3> scan, const spatial::ClosestPointIndex& mesh,
                           const RobustSettings& s, const Transform& T, double sigma, double diag,
                           const CancelToken* cancel, const std::function<void(const char*)>& lap,
                           RobustResult* out) {
  std::vector<Vec3> subset;
  if (s.voxel_mm > 0) {
    DELTAVOL_ASSIGN_OR_RETURN(subset, preprocess::VoxelDownsample(scan, s.voxel_mm));
    subset = Strided(subset, s.max_points);
  } else {
    subset = Strided(scan, s.max_points);
  }
  FitState f = Refine(subset, mesh, s, T, sigma, s.max_iterations, diag / 2, cancel);
  if (cancel && cancel->cancelled()) return CancelledError("registration cancelled");
  lap("fine");
  // A free turn about an axis: search it over the full circle, then settle again.
  const TurnSearch turn = SearchFreeTurn(subset, mesh, f.H, diag / 2, f.T, s.tukey_c * f.sigma,
                                         s.turn_step_deg, s.turn_points);
  out->turn_searched = turn.searched;
  out->turn_deg = turn.turn_deg;
  if (turn.turn_deg != 0) {
    const int before = f.iterations;
    f = Refine(subset, mesh, s, turn.T, f.sigma, s.max_iterations, diag / 2, cancel);
    f.iterations += before;
    if (cancel && cancel->cancelled()) return CancelledError("registration cancelled");
  }
  if (turn.searched) lap("turn_search");
  // Three free turns about one centre: search the rotations, then settle again (2c).
  const RotationSearch rot = SearchFreeRotation(subset, mesh, s, f, diag / 2, cancel);
  out->rotation_searched = rot.searched;
  out->rotation_deg = rot.angle_deg;
  if (rot.angle_deg != 0) {
    const int before = f.iterations;
    f = rot.fit;
    f.iterations += before;
  }
  if (cancel && cancel->cancelled()) return CancelledError("registration cancelled");
  if (rot.searched) lap("rotation_search");
  return f;
}

// The inlier fraction and RMS of the last pass (its step moved points by less than the
// tolerance, so there is no need for another pass); returns the inlier distance used.
double FinalInliers(const FitState& last, size_t points, const RobustSettings& s,
                    RobustResult* out) {
  const double d_in =
      s.inlier_distance_mm > 0 ? s.inlier_distance_mm : std::max(3 * last.sigma, 0.05);
  size_t n = 0;
  double sum = 0;
  for (double d : last.distances) {
    if (!(d <= d_in)) continue;
    ++n;
    sum += d * d;
  }
  out->fit.inlier_fraction = static_cast<double>(n) / points;
  out->fit.rms_mm = n ? std::sqrt(sum / n) : 0;
  return d_in;
}

// FAILED_PRECONDITION when the scan is not of this part. The inlier distance follows the fit's
// own sigma, which a scan of another part inflates, so two more checks: the fine fit must
// settle, and the best pose hypothesis must have had as many points near the mesh as the final
// check asks for.
Status CheckMatch(const RobustResult& out, const RobustSettings& s, double d_in) {
  auto mismatch = [&](const std::string& why) {
    return FailedPreconditionError("the scan does not match this part: " + why);
  };
  const std::string needed =
      " (at least " + std::to_string(static_cast<int>(100 * s.min_inlier_fraction)) + " % needed)";
  if (!out.fit.converged) {
    return mismatch("the registration did not settle in " + std::to_string(out.fit.iterations) +
                    " iterations (residual sigma " + std::to_string(out.sigma_mm) + " mm)");
  }
  if (out.hypothesis >= 0 && out.hypothesis_score < s.min_inlier_fraction) {
    return mismatch("the best of the pose hypotheses has only " +
                    std::to_string(static_cast<int>(100 * out.hypothesis_score)) +
                    " % of its points near the mesh" + needed);
  }
  if (out.fit.inlier_fraction < s.min_inlier_fraction) {
    return mismatch("only " + std::to_string(static_cast<int>(100 * out.fit.inlier_fraction)) +
                    " % of its points lie within " + std::to_string(d_in) +
                    " mm of the mesh after registration" + needed);
  }
  return OkStatus();
}

// The pose's sensitivity: free directions and the translation and rotation stddevs, the rotation
// rows scaled by the part radius so both blocks are in mm.
void Sensitivity(const FitState& last, double diag, RobustResult* out) {
  const Directions d = ScaledDirections(last.H, diag / 2);
  const Vec6& scale = d.scale;
  Mat6 cov = Mat6::Zero();
  for (int k = 0; k < 6; ++k) {
    const double ev = d.es.eigenvalues()[k];
    if (ev < kFreeRatio * d.top) {  // weaker than 1/500 of the best-constrained direction
      ++out->free_dofs;
      continue;
    }
    cov += (last.sigma * last.sigma / ev) * d.es.eigenvectors().col(k) *
           d.es.eigenvectors().col(k).transpose();
  }
  cov = scale.asDiagonal().inverse() * cov * scale.asDiagonal().inverse();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> et(cov.bottomRightCorner<3, 3>());
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> er(cov.topLeftCorner<3, 3>());
  out->translation_stddev_mm = std::sqrt(std::max(0.0, et.eigenvalues().maxCoeff()));
  out->rotation_stddev_deg = std::sqrt(std::max(0.0, er.eigenvalues().maxCoeff())) * 180 / M_PI;
}

}  // namespace

StatusOr<RobustResult> RegisterRobust(std::span<const Vec3> scan,
                                      const spatial::ClosestPointIndex& mesh,
                                      const RobustSettings& s, bool has_initial,
                                      const Transform& initial, const CancelToken* cancel) {
  DELTAVOL_RETURN_IF_ERROR(CheckRobustSettings(scan, s));
  RobustResult out;
  auto t0 = std::chrono::steady_clock::now();
  auto lap = [&](const char* part) {
    const auto now = std::chrono::steady_clock::now();
    out.timings_s.emplace_back(part, std::chrono::duration<double>(now - t0).count());
    t0 = now;
  };
  const double diag = ComputeAabb(mesh.mesh().vertices).diagonal();
  const double start_sigma = std::max(0.02 * diag, s.min_sigma_mm);
  Transform T = initial;
  if (!has_initial && s.global) {
    DELTAVOL_ASSIGN_OR_RETURN(T, GlobalSearch(scan, mesh, s, diag, start_sigma, cancel, &out));
    lap("global");
  }
  DELTAVOL_ASSIGN_OR_RETURN(
      const FitState f,
      FineFit(scan, mesh, s, T, has_initial || !s.global ? start_sigma : start_sigma * 0.25, diag,
              cancel, lap, &out));
  // The last pass: on every point, or on a strided `final_points` of a larger scan. Its pose
  // error (the stddevs below, sigma / sqrt(n) along the constrained directions) stays far below
  // the noise, and the cost stops growing with the scan.
  std::vector<Vec3> final_subset;
  if (s.final_points > 0 && scan.size() > s.final_points)
    final_subset = Strided(scan, s.final_points);
  const std::span<const Vec3> last_pts = final_subset.empty() ? scan : final_subset;
  const FitState last =
      Refine(last_pts, mesh, s, f.T, f.sigma, s.final_iterations, diag / 2, cancel);
  out.fit.T_mesh_scan = last.T;
  out.fit.iterations = f.iterations + last.iterations;
  out.fit.converged = f.converged;
  out.sigma_mm = last.sigma;
  out.fit.points_used = last_pts.size();
  const double d_in = FinalInliers(last, last_pts.size(), s, &out);
  DELTAVOL_RETURN_IF_ERROR(CheckMatch(out, s, d_in));
  Sensitivity(last, diag, &out);
  lap("final");
  return out;
}

}  // namespace deltavol::registration

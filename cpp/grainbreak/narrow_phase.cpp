// Narrow phase: separating axis test, reference/incident face clipping, exact closest features.
//
// All the work happens in the body frame of A (B's vertices and normals are brought into it);
// the manifold is mapped to the world at the end. Axis choice follows the separating axis theorem
// for polyhedra: face normals of both bodies and the cross products of the edge pairs that form a
// face of the Minkowski difference (Gauss-map arc test, D. Gregorius, "The Separating Axis Test
// between Convex Polyhedra", GDC 2013). For a penetrating pair the best axis is the exact
// minimum-penetration direction. For a separated pair it is only a lower bound of the distance:
// when no feature pair realises it, the true closest features are found by brute force.
#include "grainbreak/narrow_phase.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

namespace grainbreak {

namespace {

// Tolerances (fractions of the larger shape size, except the bias: of the smaller one).
constexpr double kRoundoff = 1e-12;  // a feature pair realises the SAT distance within this
constexpr double kClipBand = 1e-9;   // vertices this far outside a clip plane count as inside
constexpr double kAxisBias = 1e-6;   // faces win over edge axes / ties between A and B within this
constexpr double kParallelSine = 1e-6;  // edges this close to parallel touch along a segment

constexpr double kInfinity = std::numeric_limits<double>::infinity();

// Fixed-capacity array on the stack, with a heap fallback for unusually large shapes.
template <class T, int N>
class ScratchArray {
 public:
  explicit ScratchArray(int capacity) {
    if (capacity > N) {
      heap_.resize(capacity);
      data_ = heap_.data();
    }
  }
  T& operator[](int i) { return data_[i]; }
  const T& operator[](int i) const { return data_[i]; }
  T* data() { return data_; }

 private:
  T inline_[N];
  std::vector<T> heap_;
  T* data_ = inline_;
};

// One body expressed in the working frame (A's body frame).
struct BodyView {
  const ConvexShape* shape;
  const Vec3* vertices;  // #V, working frame
  const Vec3* normals;   // #F unit outward face normals, working frame
  const double* planes;  // #F plane offsets, working frame
  Mat3 rotation;         // body frame -> working frame (for side-plane normals)
};

// Feature ids: the pair (feature of A, feature of B) that produced a point, as
// code_a << 32 | code_b with vertex v -> 3v, edge e -> 3e + 1, face f -> 3f + 2. The same
// features give the same id whichever body holds the reference face and whichever path found it.
uint64_t vertex_code(int v) { return 3 * uint64_t(v); }
uint64_t edge_code(int e) { return 3 * uint64_t(e) + 1; }
uint64_t face_code(int f) { return 3 * uint64_t(f) + 2; }
uint64_t pair_feature_id(uint64_t code_a, uint64_t code_b) { return (code_a << 32) | code_b; }

// Feature of a face polygon at a point of its plane, from the polygon edge lines it lies on
// (within `band`): none -> the face, one -> that edge, two consecutive -> their common corner.
uint64_t polygon_feature_code(const ConvexShape& s, int face, const Vec3* side_normals, const Vec3* corners,
                              const Vec3& p, double band) {
  const int begin = s.face_offsets[face], count = s.face_offsets[face + 1] - begin;
  int first = -1, second = -1;
  for (int k = 0; k < count && second < 0; ++k) {
    if (std::abs(side_normals[k].dot(p - corners[s.face_vertices[begin + k]])) > band) continue;
    (first < 0 ? first : second) = k;
  }
  if (first < 0) return face_code(face);
  if (second < 0) return edge_code(s.face_edges[begin + first]);
  if (second == first + 1) return vertex_code(s.face_vertices[begin + second]);
  if (first == 0 && second == count - 1) return vertex_code(s.face_vertices[begin]);
  return edge_code(s.face_edges[begin + first]);
}

// Closest points of segments p1-q1 and p2-q2 (C. Ericson, Real-Time Collision Detection, 5.1.9).
void closest_segment_points(const Vec3& p1, const Vec3& q1, const Vec3& p2, const Vec3& q2, double& s, double& t) {
  const Vec3 d1 = q1 - p1, d2 = q2 - p2, r = p1 - p2;
  const double a = d1.squaredNorm(), e = d2.squaredNorm(), f = d2.dot(r);
  const double c = d1.dot(r), b = d1.dot(d2), denom = a * e - b * b;
  s = denom > 0 ? std::clamp((b * f - c * e) / denom, 0.0, 1.0) : 0.0;
  t = (b * s + f) / e;
  if (t < 0) {
    t = 0;
    s = std::clamp(-c / a, 0.0, 1.0);
  } else if (t > 1) {
    t = 1;
    s = std::clamp((b - c) / a, 0.0, 1.0);
  }
}

// Candidate manifold point before reduction (working frame).
struct Candidate {
  Vec3 point;
  double gap;
  uint64_t id;
};

// Keeps at most 4 of n candidates: the deepest, the farthest from it, then the two that add the
// most area (ties within `tol` go to the first candidate, so that the choice is stable in time).
int reduce_to_four(const Candidate* c, int n, const Vec3& normal, double tol, int chosen[4]) {
  if (n <= 4) {
    for (int i = 0; i < n; ++i) chosen[i] = i;
    return n;
  }
  auto first_max = [&](auto score, double tie) {
    double best = -kInfinity;
    for (int i = 0; i < n; ++i) best = std::max(best, score(i));
    for (int i = 0; i < n; ++i)
      if (score(i) >= best - tie) return i;
    return 0;
  };
  const int i1 = first_max([&](int i) { return -c[i].gap; }, tol);
  const int i2 = first_max([&](int i) { return (c[i].point - c[i1].point).norm(); }, tol);
  const double area_tol = tol * (c[i2].point - c[i1].point).norm();
  auto signed_area = [&](const Vec3& u, const Vec3& v, const Vec3& w) { return 0.5 * normal.dot((v - u).cross(w - u)); };
  const int i3 = first_max([&](int i) { return std::abs(signed_area(c[i1].point, c[i2].point, c[i].point)); }, area_tol);
  // Triangle i1, i2, i3 made counter-clockwise about the normal; i4 adds the most area outside it.
  int tri[3] = {i1, i2, i3};
  if (signed_area(c[i1].point, c[i2].point, c[i3].point) < 0) std::swap(tri[1], tri[2]);
  auto added_area = [&](int i) {
    double added = 0;
    for (int k = 0; k < 3; ++k) added = std::max(added, -signed_area(c[tri[k]].point, c[tri[(k + 1) % 3]].point, c[i].point));
    return added;
  };
  const int i4 = first_max(added_area, area_tol);
  int count = 0;
  for (int i = 0; i < n; ++i)
    if (i == i1 || i == i2 || i == i3 || (i == i4 && added_area(i4) > area_tol)) chosen[count++] = i;
  return count;
}

// Result of one manifold construction in the working frame.
struct LocalManifold {
  Vec3 normal = Vec3::UnitZ();
  int count = 0;
  Candidate points[4];
  double area = 0;
  double min_gap = kInfinity;  // over all clipped points (before the alert filter)
};

// Face contact: clips the incident face of `inc` (the face around `support_vertex` that holds most
// of inc's deepest vertices, then the most anti-parallel) against the side planes of `ref_face`.
void face_manifold(const BodyView& ref, int ref_face, const BodyView& inc, int support_vertex, bool ref_is_b,
                   double alert, double band, LocalManifold& out) {
  const ConvexShape& rs = *ref.shape;
  const ConvexShape& is = *inc.shape;
  const Vec3 n = ref.normals[ref_face];
  const double d = ref.planes[ref_face];

  // Incident face.
  const double deepest = n.dot(inc.vertices[support_vertex]);
  int inc_face = -1, best_count = -1;
  double best_dot = kInfinity;
  for (int k = is.vertex_face_offsets[support_vertex]; k < is.vertex_face_offsets[support_vertex + 1]; ++k) {
    const int g = is.vertex_faces[k];
    int count = 0;
    for (int m = is.face_offsets[g]; m < is.face_offsets[g + 1]; ++m)
      count += n.dot(inc.vertices[is.face_vertices[m]]) <= deepest + band;
    const double dot = n.dot(inc.normals[g]);
    if (count > best_count || (count == best_count && dot < best_dot)) {
      inc_face = g;
      best_count = count;
      best_dot = dot;
    }
  }

  // Side-plane normals of both faces in the working frame.
  const int inc_begin = is.face_offsets[inc_face], inc_count = is.face_offsets[inc_face + 1] - inc_begin;
  const int ref_begin = rs.face_offsets[ref_face], ref_count = rs.face_offsets[ref_face + 1] - ref_begin;
  ScratchArray<Vec3, 16> ref_sides(ref_count), inc_sides(inc_count);
  for (int j = 0; j < ref_count; ++j) ref_sides[j] = ref.rotation * rs.face_side_normals[ref_begin + j];
  for (int k = 0; k < inc_count; ++k) inc_sides[k] = inc.rotation * is.face_side_normals[inc_begin + k];

  // Sutherland-Hodgman clipping of the incident polygon by the reference side planes (a vertex
  // within `band` outside a plane is kept as it is), ping-ponging two buffers.
  const int capacity = inc_count + ref_count + 1;
  ScratchArray<Vec3, 32> buffer_a(capacity), buffer_b(capacity);
  Vec3* poly = buffer_a.data();
  Vec3* next_poly = buffer_b.data();
  int count = inc_count;
  for (int k = 0; k < inc_count; ++k) poly[k] = inc.vertices[is.face_vertices[inc_begin + k]];
  for (int j = 0; j < ref_count && count > 0; ++j) {
    const Vec3& side = ref_sides[j];
    const Vec3& origin = ref.vertices[rs.face_vertices[ref_begin + j]];
    int out_count = 0;
    for (int k = 0; k < count; ++k) {
      const Vec3& P = poly[k];
      const Vec3& Q = poly[(k + 1) % count];
      const double dP = side.dot(P - origin), dQ = side.dot(Q - origin);
      const bool inP = dP >= -band, inQ = dQ >= -band;
      if (inP) next_poly[out_count++] = P;
      // A crossing strictly between P and Q adds the point where the edge meets the plane.
      if ((inP && !inQ && dP > 0) || (!inP && inQ && dQ > 0)) next_poly[out_count++] = P + dP / (dP - dQ) * (Q - P);
    }
    std::swap(poly, next_poly);
    count = out_count;
  }

  // Gaps, midway points, overlap area, alert filter.
  out.normal = ref_is_b ? Vec3(-n) : n;
  out.count = 0;
  out.area = 0;
  out.min_gap = kInfinity;
  // Feature pair of a clipped vertex, named by the lowest-dimensional features of both faces it
  // lies on, so that a point has one id whichever face is the reference.
  auto feature_id = [&](const Vec3& p) {
    const uint64_t ref_code = polygon_feature_code(rs, ref_face, ref_sides.data(), ref.vertices, p, band);
    const uint64_t inc_code = polygon_feature_code(is, inc_face, inc_sides.data(), inc.vertices, p, band);
    return ref_is_b ? pair_feature_id(inc_code, ref_code) : pair_feature_id(ref_code, inc_code);
  };
  ScratchArray<Candidate, 32> candidates(std::max(count, 1));
  int num_candidates = 0;
  for (int k = 0; k < count; ++k) {
    const Vec3& p = poly[k];
    out.area += 0.5 * n.dot(p.cross(poly[(k + 1) % count]));
    const double gap = n.dot(p) - d;
    out.min_gap = std::min(out.min_gap, gap);
    if (gap > alert) continue;
    // Distinct points: clipped vertices on the same features, or at the same place (coincident
    // faces clip to repeated corners named by different features), coincide within band.
    const uint64_t id = feature_id(p);
    const Vec3 midway = p - 0.5 * gap * n;
    bool duplicate = false;
    for (int m = 0; m < num_candidates; ++m)
      duplicate = duplicate || candidates[m].id == id || (candidates[m].point - midway).squaredNorm() <= band * band;
    if (!duplicate) candidates[num_candidates++] = {midway, gap, id};
  }
  // An overlap area only for a face-face contact (at least 3 points within alert).
  out.area = num_candidates >= 3 ? std::abs(out.area) : 0.0;
  int chosen[4];
  const int kept = reduce_to_four(candidates.data(), num_candidates, n, band, chosen);
  for (int k = 0; k < kept; ++k) out.points[out.count++] = candidates[chosen[k]];
}

// Edge-edge contact along the SAT axis: one point midway between the closest points.
void edge_manifold(const BodyView& A, int ea, const BodyView& B, int eb, const Vec3& axis, LocalManifold& out,
                   bool& interior) {
  const auto& ka = A.shape->edges[ea];
  const auto& kb = B.shape->edges[eb];
  const Vec3 &pa0 = A.vertices[ka[0]], &pa1 = A.vertices[ka[1]], &pb0 = B.vertices[kb[0]], &pb1 = B.vertices[kb[1]];
  double s, t;
  closest_segment_points(pa0, pa1, pb0, pb1, s, t);
  const Vec3 pa = pa0 + s * (pa1 - pa0), pb = pb0 + t * (pb1 - pb0);
  interior = s > 0 && s < 1 && t > 0 && t < 1;
  out.normal = axis;
  out.count = 1;
  out.area = 0;
  out.points[0] = {0.5 * (pa + pb), axis.dot(pb - pa), pair_feature_id(edge_code(ea), edge_code(eb))};
  out.min_gap = out.points[0].gap;
}

// The closest features of two separated bodies, by exhaustive search over vertex-face and
// edge-edge pairs (vertex-vertex and vertex-edge pairs are edge pairs with clamped parameters),
// pruned by the running best distance: the closest vertex pair gives the first bound, and an
// edge pair is skipped when its bounding spheres are already farther apart.
struct ClosestFeatures {
  double distance = kInfinity;
  int face_body = -1;  // 0: vertex of B over a face of A, 1: vertex of A over a face of B, -1: edges
  int face = -1, vertex = -1;
  int edge_a = -1, edge_b = -1;
  double s = 0, t = 0;  // segment parameters of the edge pair
  bool parallel = false;
};

// Is p (in the face's own frame) over the polygon of face f?
bool point_over_face(const ConvexShape& sh, int f, const Vec3& p) {
  for (int k = sh.face_offsets[f]; k < sh.face_offsets[f + 1]; ++k)
    if (sh.face_side_normals[k].dot(p - sh.vertices[sh.face_vertices[k]]) < 0) return false;
  return true;
}

// An edge of `s` that ends at vertex v, with the segment parameter of v on it.
void edge_at_vertex(const ConvexShape& s, int v, int& edge, double& param) {
  for (int e = 0; e < int(s.edges.size()); ++e) {
    if (s.edges[e][0] == v || s.edges[e][1] == v) {
      edge = e;
      param = s.edges[e][0] == v ? 0.0 : 1.0;
      return;
    }
  }
}

// B's frame maps to the working frame by x -> R x + t.
ClosestFeatures closest_features(const BodyView& A, const BodyView& B, const Mat3& R, const Vec3& t, double tie) {
  const ConvexShape &sa = *A.shape, &sb = *B.shape;
  const int nva = int(sa.vertices.size()), nvb = int(sb.vertices.size());
  const int nea = int(sa.edges.size()), neb = int(sb.edges.size());
  ClosestFeatures best;

  // Bound: the closest pair of vertices.
  int va_best = 0, vb_best = 0;
  double best2 = kInfinity;
  for (int i = 0; i < nva; ++i) {
    for (int j = 0; j < nvb; ++j) {
      const double d2 = (B.vertices[j] - A.vertices[i]).squaredNorm();
      if (d2 < best2) {
        best2 = d2;
        va_best = i;
        vb_best = j;
      }
    }
  }
  best.distance = std::sqrt(best2);

  // Vertex over a face: preferred on ties, since a face gives the fuller manifold.
  auto try_face = [&](int which, int f, int v, double h, bool over) {
    const bool face_best = best.face_body >= 0;
    if (h < 0 || !(h < best.distance - tie || (!face_best && h <= best.distance + tie)) || !over) return;
    best.distance = std::min(best.distance, h);
    best.face_body = which;
    best.face = f;
    best.vertex = v;
  };
  for (int f = 0; f < sa.num_faces(); ++f)
    for (int v = 0; v < nvb; ++v) {
      const double h = A.normals[f].dot(B.vertices[v]) - A.planes[f];
      if (h >= 0 && h <= best.distance + tie) try_face(0, f, v, h, point_over_face(sa, f, B.vertices[v]));
    }
  const Mat3 Rt = R.transpose();
  for (int v = 0; v < nva; ++v) {
    const Vec3 p = Rt * (A.vertices[v] - t);  // A's vertex in B's frame
    for (int f = 0; f < sb.num_faces(); ++f) {
      const double h = sb.face_normals[f].dot(p) - sb.face_planes[f];
      if (h >= 0 && h <= best.distance + tie) try_face(1, f, v, h, point_over_face(sb, f, p));
    }
  }

  // Edge pairs: a clearly closer pair wins; among equally close ones, parallel pairs (which touch
  // along a segment) win over the others, faces over both.
  ScratchArray<Vec3, 32> mid_b(neb);
  ScratchArray<double, 32> half_b(neb);
  for (int eb = 0; eb < neb; ++eb) {
    const Vec3 &p0 = B.vertices[sb.edges[eb][0]], &p1 = B.vertices[sb.edges[eb][1]];
    mid_b[eb] = 0.5 * (p0 + p1);
    half_b[eb] = 0.5 * (p1 - p0).norm();
  }
  bool found_edge = false;
  for (int ea = 0; ea < nea; ++ea) {
    const Vec3 &pa0 = A.vertices[sa.edges[ea][0]], &pa1 = A.vertices[sa.edges[ea][1]];
    const Vec3 ua = pa1 - pa0, mid_a = 0.5 * (pa0 + pa1);
    const double half_a = 0.5 * ua.norm();
    for (int eb = 0; eb < neb; ++eb) {
      const double reach = best.distance + tie + half_a + half_b[eb];
      if ((mid_b[eb] - mid_a).squaredNorm() > reach * reach) continue;
      const Vec3 &pb0 = B.vertices[sb.edges[eb][0]], &pb1 = B.vertices[sb.edges[eb][1]];
      const Vec3 ub = pb1 - pb0;
      double s, u;
      closest_segment_points(pa0, pa1, pb0, pb1, s, u);
      const double dist = ((pb0 + u * ub) - (pa0 + s * ua)).norm();
      const bool parallel = ua.cross(ub).norm() <= kParallelSine * ua.norm() * ub.norm();
      const bool closer = dist < best.distance - tie;
      const bool better_tie = dist <= best.distance + tie && parallel && best.face_body < 0 && !best.parallel;
      if (!closer && !better_tie) continue;
      const double distance = closer ? dist : std::min(dist, best.distance);
      best = ClosestFeatures{};
      best.distance = distance;
      best.edge_a = ea;
      best.edge_b = eb;
      best.s = s;
      best.t = u;
      best.parallel = parallel;
      found_edge = true;
    }
  }
  // The vertex pair is still the best: name it by an edge at each vertex.
  if (best.face_body < 0 && !found_edge) {
    edge_at_vertex(sa, va_best, best.edge_a, best.s);
    edge_at_vertex(sb, vb_best, best.edge_b, best.t);
  }
  return best;
}

// Manifold of an edge-edge closest pair of a separated configuration (vertex-vertex, vertex-edge,
// crossing or parallel edges), along the true closest direction (`fallback_normal` when the
// distance is too small to give one).
void closest_edge_manifold(const BodyView& A, const BodyView& B, const ClosestFeatures& cf, double alert,
                           const Vec3& fallback_normal, double roundoff, LocalManifold& out) {
  const auto& ka = A.shape->edges[cf.edge_a];
  const auto& kb = B.shape->edges[cf.edge_b];
  const Vec3 &pa0 = A.vertices[ka[0]], &pa1 = A.vertices[ka[1]], &pb0 = B.vertices[kb[0]], &pb1 = B.vertices[kb[1]];
  const Vec3 ua = pa1 - pa0, ub = pb1 - pb0;
  const Vec3 pa = pa0 + cf.s * ua, pb = pb0 + cf.t * ub;
  const double length = (pb - pa).norm();
  const Vec3 n = length > roundoff ? Vec3((pb - pa) / length) : fallback_normal;
  out.normal = n;
  out.area = 0;
  out.count = 0;
  out.min_gap = cf.distance;
  // A segment parameter at (or within round-off of) an end names the vertex there.
  auto code = [](double u, const std::array<int, 2>& ends, int edge) {
    return u <= kClipBand ? vertex_code(ends[0]) : u >= 1 - kClipBand ? vertex_code(ends[1]) : edge_code(edge);
  };
  auto add = [&](double s, double t) {
    const Vec3 qa = pa0 + s * ua, qb = pb0 + t * ub;
    const double gap = n.dot(qb - qa);
    if (gap <= alert)
      out.points[out.count++] = {0.5 * (qa + qb), gap,
                                 pair_feature_id(code(s, ka, cf.edge_a), code(t, kb, cf.edge_b))};
  };
  // Parallel edges touch along the overlap of their projections: one point at each end of it.
  const double la = ua.norm(), lb = ub.norm();
  if (ua.cross(ub).norm() <= kParallelSine * la * lb) {
    const Vec3 dir = ua / la;
    const double x0 = dir.dot(pb0 - pa0), x1 = dir.dot(pb1 - pa0);
    const double lo = std::max(0.0, std::min(x0, x1)), hi = std::min(la, std::max(x0, x1));
    if (hi - lo > kClipBand * std::max(la, lb)) {
      for (const double x : {lo, hi}) {
        const double s = x / la;
        const double t = std::clamp(ub.dot(pa0 + s * ua - pb0) / (lb * lb), 0.0, 1.0);
        add(s, t);
      }
      if (out.count == 2 && out.points[0].id != out.points[1].id) return;
      out.count = 0;
    }
  }
  add(cf.s, cf.t);
}

// Best separating axis over the face normals of one body against the other body's vertices.
struct FaceAxis {
  double separation = -kInfinity;
  int face = -1;
  int support_vertex = -1;  // deepest vertex of the other body along the face normal
};

// Faces whose separations tie within `tie` (touching polyhedra, e.g. two subgrains meeting at a
// vertex, are separated by a whole cone of planes) go to the normal closest to `toward`, the
// direction from the face body's centre to the other's: the plane between them, not a side face.
bool best_face_axis(const BodyView& face_body, const BodyView& vertex_body, double alert, const Vec3& toward,
                    double tie, FaceAxis& best) {
  const int nv = int(vertex_body.shape->vertices.size());
  const int nf = face_body.shape->num_faces();
  constexpr int kMaxTied = 64;
  double separation[kMaxTied];
  int support[kMaxTied];
  for (int f = 0; f < nf; ++f) {
    const Vec3 n = face_body.normals[f];
    double lowest = kInfinity;
    int argmin = 0;
    for (int v = 0; v < nv; ++v) {
      const double h = n.dot(vertex_body.vertices[v]);
      if (h < lowest) {
        lowest = h;
        argmin = v;
      }
    }
    const double s = lowest - face_body.planes[f];
    if (s > alert) return false;
    if (f < kMaxTied) {
      separation[f] = s;
      support[f] = argmin;
    }
    if (s > best.separation) best = {s, f, argmin};
  }
  if (nf > kMaxTied) return true;
  double best_alignment = face_body.normals[best.face].dot(toward);
  const double best_separation = best.separation;
  for (int f = 0; f < nf; ++f) {
    const double alignment = face_body.normals[f].dot(toward);
    if (separation[f] >= best_separation - tie && alignment > best_alignment + 1e-12) {
      best = {separation[f], f, support[f]};
      best_alignment = alignment;
    }
  }
  return true;
}

// Best edge-edge axis among the pairs that form a face of the Minkowski difference.
struct EdgeAxis {
  double separation = -kInfinity;
  int edge_a = -1, edge_b = -1;
  Vec3 axis = Vec3::Zero();
};

// Gauss-map test of one edge of A (vector ua, face normals na0, na1) against the n edges of B
// given as coordinate arrays u{x,y,z}, n0{x,y,z}, n1{x,y,z} (each of length n, in that order in
// `soa`): crossing[k] = 1 when the arc of edge a and the negated arc of edge k cross.
void gauss_arcs_cross(const double* __restrict soa, int n, const Vec3& ua, const Vec3& na0, const Vec3& na1,
                      int64_t* __restrict crossing) {
  const double *ux = soa, *uy = ux + n, *uz = uy + n, *n0x = uz + n, *n0y = n0x + n, *n0z = n0y + n;
  const double *n1x = n0z + n, *n1y = n1x + n, *n1z = n1y + n;
  const double ax = ua.x(), ay = ua.y(), az = ua.z();
  const double p0x = na0.x(), p0y = na0.y(), p0z = na0.z(), p1x = na1.x(), p1y = na1.y(), p1z = na1.z();
  for (int k = 0; k < n; ++k) {
    const double cba = n0x[k] * ax + n0y[k] * ay + n0z[k] * az;
    const double dba = n1x[k] * ax + n1y[k] * ay + n1z[k] * az;
    const double adc = -(p0x * ux[k] + p0y * uy[k] + p0z * uz[k]);
    const double bdc = -(p1x * ux[k] + p1y * uy[k] + p1z * uz[k]);
    crossing[k] = int64_t(cba * dba < 0) & int64_t(adc * bdc < 0) & int64_t(cba * bdc > 0);
  }
}

bool best_edge_axis(const BodyView& A, const BodyView& B, double alert, EdgeAxis& best) {
  const ConvexShape &sa = *A.shape, &sb = *B.shape;
  const int nea = int(sa.edges.size()), neb = int(sb.edges.size());
  // B's edge vectors and adjacent face normals as separate coordinate arrays (structure of
  // arrays), so that the Gauss-map test of one edge of A against all edges of B vectorises.
  ScratchArray<double, 64 * 9> soa(9 * neb);
  double *ux = soa.data(), *uy = ux + neb, *uz = uy + neb;
  double *n0x = uz + neb, *n0y = n0x + neb, *n0z = n0y + neb;
  double *n1x = n0z + neb, *n1y = n1x + neb, *n1z = n1y + neb;
  for (int eb = 0; eb < neb; ++eb) {
    const Vec3 u = B.vertices[sb.edges[eb][1]] - B.vertices[sb.edges[eb][0]];
    const Vec3 &n0 = B.normals[sb.edge_faces[eb][0]], &n1 = B.normals[sb.edge_faces[eb][1]];
    ux[eb] = u.x(), uy[eb] = u.y(), uz[eb] = u.z();
    n0x[eb] = n0.x(), n0y[eb] = n0.y(), n0z[eb] = n0.z();
    n1x[eb] = n1.x(), n1y[eb] = n1.y(), n1z[eb] = n1.z();
  }
  ScratchArray<int64_t, 64> crossing(neb);
  ScratchArray<int, 64> crossed(neb);
  const double alert_key = alert * std::abs(alert);
  double best_key = 0, best_len2 = 1, best_h = 0;
  for (int ea = 0; ea < nea; ++ea) {
    const Vec3& pa = A.vertices[sa.edges[ea][0]];
    const Vec3 ua = A.vertices[sa.edges[ea][1]] - pa;
    const Vec3 &na0 = A.normals[sa.edge_faces[ea][0]], &na1 = A.normals[sa.edge_faces[ea][1]];
    gauss_arcs_cross(soa.data(), neb, ua, na0, na1, crossing.data());
    // The crossing edges of B, in increasing order, gathered without a branch (few edges cross:
    // a branch per edge mispredicts; docs/design.md, Cost of a step).
    int num_crossed = 0;
    for (int eb = 0; eb < neb; ++eb) {
      crossed[num_crossed] = eb;
      num_crossed += int(crossing[eb]);
    }
    const double ua2 = ua.squaredNorm();
    const Vec3 outward = na0 + na1;
    for (int c = 0; c < num_crossed; ++c) {
      const int eb = crossed[c];
      // Separation s = h / |axis| along the axis oriented from A outward, compared through
      // the monotone key s|s| = h|h| / |axis|^2 cross-multiplied: no square root or division.
      const Vec3 ub(ux[eb], uy[eb], uz[eb]);
      Vec3 axis = ua.cross(ub);
      const double len2 = axis.squaredNorm();
      if (len2 <= kParallelSine * kParallelSine * ua2 * ub.squaredNorm()) continue;
      if (axis.dot(outward) < 0) axis = -axis;
      const double h = axis.dot(B.vertices[sb.edges[eb][0]] - pa);
      const double key = h * std::abs(h);
      if (key > alert_key * len2) return false;
      if (best.edge_a < 0 || key * best_len2 > best_key * len2) {
        best = {0, ea, eb, axis};
        best_key = key;
        best_len2 = len2;
        best_h = h;
      }
    }
  }
  if (best.edge_a >= 0) {
    const double len = std::sqrt(best_len2);
    best.separation = best_h / len;
    best.axis /= len;
  }
  return true;
}

// True when a lies before b in lexicographic order of coordinates.
bool lexicographically_less(const Vec3& a, const Vec3& b) {
  for (int k = 0; k < 3; ++k)
    if (a[k] != b[k]) return a[k] < b[k];
  return false;
}

}  // namespace

bool separated_by_face_plane(const PosedShape& a, const PosedShape& b, double alert) {
  const Vec3 d = b.position - a.position;
  const double threshold = alert + 1e-12 * (d.norm() + a.shape->bounding_radius + b.shape->bounding_radius);
  const int nva = int(a.shape->vertices.size()), nvb = int(b.shape->vertices.size());
  // Faces of A against B's vertices (relative to A's centre), then faces of B against A's; a
  // face is given up at the first vertex within reach of its plane.
  for (int f = 0; f < a.shape->num_faces(); ++f) {
    const Vec3& n = a.rotated_normals[f];
    const double reach = a.shape->face_planes[f] + threshold;
    int v = 0;
    while (v < nvb && n.dot(d + b.rotated_vertices[v]) > reach) ++v;
    if (v == nvb) return true;
  }
  for (int f = 0; f < b.shape->num_faces(); ++f) {
    const Vec3& n = b.rotated_normals[f];
    const double reach = b.shape->face_planes[f] + threshold;
    int v = 0;
    while (v < nva && n.dot(a.rotated_vertices[v] - d) > reach) ++v;
    if (v == nva) return true;
  }
  return false;
}

bool collide(const ConvexShape& a, const Pose& pose_a, const ConvexShape& b, const Pose& pose_b, double alert,
             Manifold& out) {
  out.count = 0;
  out.area = 0;
  const double scale = std::max(a.size, b.size);
  const double band = kClipBand * scale;
  const double roundoff = kRoundoff * scale;
  const double bias = kAxisBias * std::min(a.size, b.size);

  // B in A's body frame.
  const Mat3 R = pose_a.R.transpose() * pose_b.R;
  const Vec3 t = pose_a.R.transpose() * (pose_b.x - pose_a.x);
  // Bounding spheres about the frame origins farther apart than alert.
  const double reach = a.bounding_radius + b.bounding_radius + alert;
  if (t.squaredNorm() > reach * reach) return false;
  const int nvb = int(b.vertices.size()), nfb = b.num_faces();
  ScratchArray<Vec3, 32> b_vertices(nvb), b_normals(nfb);
  ScratchArray<double, 32> b_planes(nfb);
  for (int v = 0; v < nvb; ++v) b_vertices[v] = R * b.vertices[v] + t;
  for (int f = 0; f < nfb; ++f) {
    b_normals[f] = R * b.face_normals[f];
    b_planes[f] = b.face_planes[f] + b_normals[f].dot(t);
  }
  const BodyView A{&a, a.vertices.data(), a.face_normals.data(), a.face_planes.data(), Mat3::Identity()};
  const BodyView B{&b, b_vertices.data(), b_normals.data(), b_planes.data(), R};

  // Separating axis test, leaving at the first axis that separates by more than alert.
  FaceAxis face_a, face_b;
  EdgeAxis edge;
  const Vec3 a_to_b = t.norm() > 0 ? Vec3(t.normalized()) : Vec3::Zero();
  if (!best_face_axis(A, B, alert, a_to_b, bias, face_a) || !best_face_axis(B, A, alert, -a_to_b, bias, face_b) ||
      !best_edge_axis(A, B, alert, edge))
    return false;

  // Preferred reference face: the better separation; near-ties go to the normal closer to the
  // line of centres, then to the larger face, then to the body that comes first in lexicographic
  // order of position (all independent of the A/B order).
  bool prefer_b;
  const double align_a = A.normals[face_a.face].dot(a_to_b), align_b = -B.normals[face_b.face].dot(a_to_b);
  if (face_b.separation > face_a.separation + bias) {
    prefer_b = true;
  } else if (face_a.separation > face_b.separation + bias) {
    prefer_b = false;
  } else if (std::abs(align_a - align_b) > 1e-9) {
    prefer_b = align_b > align_a;
  } else {
    const double area_a = a.face_areas[face_a.face], area_b = b.face_areas[face_b.face];
    if (std::abs(area_a - area_b) > kClipBand * std::max(area_a, area_b))
      prefer_b = area_b > area_a;
    else
      prefer_b = lexicographically_less(pose_b.x, pose_a.x);
  }

  // Candidate axes, in order of preference: the preferred face, the other face, the edge pair;
  // an axis within `bias` of the best separation is taken when its manifold realises that
  // separation (the deepest feature of the other body lies over the reference face, or the
  // closest points are inside both edges). Otherwise the axis of the best separation is used.
  enum Axis { FaceA, FaceB, Edge };
  const Axis order[3] = {prefer_b ? FaceB : FaceA, prefer_b ? FaceA : FaceB, Edge};
  auto separation_of = [&](Axis axis) {
    return axis == FaceA ? face_a.separation : axis == FaceB ? face_b.separation : edge.separation;
  };
  double best_separation = std::max(face_a.separation, face_b.separation);
  Axis best_axis = face_b.separation > face_a.separation ? FaceB : FaceA;
  if (edge.edge_a >= 0 && edge.separation > best_separation) {
    best_separation = edge.separation;
    best_axis = Edge;
  }
  LocalManifold local;
  auto build = [&](Axis axis) {
    // Returns whether the manifold realises the axis' separation.
    if (axis == Edge) {
      bool interior;
      edge_manifold(A, edge.edge_a, B, edge.edge_b, edge.axis, local, interior);
      return interior && local.min_gap <= edge.separation + roundoff;
    }
    const FaceAxis& fa = axis == FaceB ? face_b : face_a;
    if (axis == FaceB)
      face_manifold(B, fa.face, A, fa.support_vertex, true, alert, band, local);
    else
      face_manifold(A, fa.face, B, fa.support_vertex, false, alert, band, local);
    // Its deepest point shows the pair's separation (the best over all axes, which this face's own
    // may trail by up to `bias`): flush faces tilted by round-off keep their face manifold
    // instead of flipping to a one-point edge contact from one step to the next (issue 11).
    return local.count > 0 && local.min_gap <= best_separation + roundoff;
  };
  bool realised = false;
  Axis used = best_axis;
  for (const Axis axis : order) {
    if ((axis == Edge && edge.edge_a < 0) || separation_of(axis) < best_separation - bias) continue;
    used = axis;
    if ((realised = build(axis))) break;
  }
  if (!realised && used != best_axis) {
    used = best_axis;
    build(best_axis);
  }
  const double separation = separation_of(used);

  if (separation > 0 && !realised) {
    // Separated, and no feature pair along the SAT axis is that close: the true closest features.
    const ClosestFeatures cf = closest_features(A, B, R, t, roundoff);
    if (cf.distance > alert) return false;
    if (cf.distance > roundoff || local.count == 0) {
      if (cf.face_body == 0)
        face_manifold(A, cf.face, B, cf.vertex, false, alert, band, local);
      else if (cf.face_body == 1)
        face_manifold(B, cf.face, A, cf.vertex, true, alert, band, local);
      else
        closest_edge_manifold(A, B, cf, alert, local.normal, roundoff, local);
    }
  }
  if (local.count == 0 && separation <= 0 && used != Edge) {
    // Penetrating, but clipping lost every point (round-off): the deepest vertex alone.
    const bool ref_is_b = used == FaceB;
    const FaceAxis& fa = ref_is_b ? face_b : face_a;
    const BodyView& inc = ref_is_b ? A : B;
    const Vec3 n = ref_is_b ? B.normals[fa.face] : A.normals[fa.face];
    const Vec3& p = inc.vertices[fa.support_vertex];
    local.normal = ref_is_b ? Vec3(-n) : n;
    local.points[0] = {p - 0.5 * separation * n, separation,
                       ref_is_b ? pair_feature_id(vertex_code(fa.support_vertex), face_code(fa.face))
                                : pair_feature_id(face_code(fa.face), vertex_code(fa.support_vertex))};
    local.count = 1;
  }
  if (local.count == 0) return false;

  // To the world.
  out.normal = pose_a.R * local.normal;
  out.count = local.count;
  out.area = local.area;
  for (int k = 0; k < local.count; ++k) {
    out.points[k].point = pose_a.x + pose_a.R * local.points[k].point;
    out.points[k].gap = local.points[k].gap;
    out.points[k].feature_id = local.points[k].id;
  }
  return true;
}

}  // namespace grainbreak

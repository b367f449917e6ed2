// Shared-face search for bonds and fragment labelling (union-find).
#include "grainbreak/bond.hpp"

#include <cmath>
#include <numeric>

#include "grainbreak/convex_shape.hpp"

namespace grainbreak {

namespace {

// World-space polygon of face f.
std::vector<Vec3> face_polygon(const ConvexShape& s, const Pose& pose, int f) {
  std::vector<Vec3> poly;
  for (int k = s.face_offsets[f]; k < s.face_offsets[f + 1]; ++k)
    poly.push_back(pose.x + pose.R * s.vertices[s.face_vertices[k]]);
  return poly;
}

// Clips polygon `subject` by the half-spaces inside the edges of convex polygon `clip` (both in
// the plane with unit normal n, `clip` counter-clockwise about n). Points within `tolerance` of an
// edge line count as on it, so coincident edges add no spurious crossing points.
std::vector<Vec3> clip_polygon(std::vector<Vec3> subject, const std::vector<Vec3>& clip, const Vec3& n,
                               double tolerance) {
  const size_t m = clip.size();
  for (size_t e = 0; e < m && !subject.empty(); ++e) {
    const Vec3& p0 = clip[e];
    const Vec3 inward = n.cross(clip[(e + 1) % m] - p0).normalized();
    std::vector<Vec3> out;
    for (size_t k = 0; k < subject.size(); ++k) {
      const Vec3& s0 = subject[k];
      const Vec3& s1 = subject[(k + 1) % subject.size()];
      const double d0 = inward.dot(s0 - p0), d1 = inward.dot(s1 - p0);
      if (d0 >= -tolerance) out.push_back(s0);
      if ((d0 < -tolerance && d1 > tolerance) || (d0 > tolerance && d1 < -tolerance))
        out.push_back(s0 + (d0 / (d0 - d1)) * (s1 - s0));
    }
    subject.swap(out);
  }
  return subject;
}

double polygon_area(const std::vector<Vec3>& poly, const Vec3& n) {
  Vec3 sum = Vec3::Zero();
  for (size_t k = 0; k < poly.size(); ++k) sum += poly[k].cross(poly[(k + 1) % poly.size()]);
  return 0.5 * sum.dot(n);
}

}  // namespace

bool shared_face(const ConvexShape& a, const Pose& pa, const ConvexShape& b, const Pose& pb, double tolerance,
                 std::vector<Vec3>& polygon, Vec3& normal_ab, double& area) {
  double best_area = 0;
  for (int fa = 0; fa < a.num_faces(); ++fa) {
    const Vec3 na = pa.R * a.face_normals[fa];
    const Vec3 xa = pa.x + pa.R * a.vertices[a.face_vertices[a.face_offsets[fa]]];
    for (int fb = 0; fb < b.num_faces(); ++fb) {
      const Vec3 nb = pb.R * b.face_normals[fb];
      if (na.dot(nb) > -1.0 + 1e-9) continue;
      // Every vertex of B's face must lie in A's face plane.
      const std::vector<Vec3> poly_b = face_polygon(b, pb, fb);
      bool coplanar = true;
      for (const Vec3& p : poly_b) coplanar = coplanar && std::abs(na.dot(p - xa)) <= tolerance;
      if (!coplanar) continue;
      // Overlap: B's face (reversed to run CCW about na) clipped by A's face.
      std::vector<Vec3> subject(poly_b.rbegin(), poly_b.rend());
      std::vector<Vec3> overlap = clip_polygon(subject, face_polygon(a, pa, fa), na, tolerance);
      // Drop points closer than the tolerance to their predecessor (clipping at shared vertices).
      std::vector<Vec3> clean;
      for (const Vec3& p : overlap)
        if (clean.empty() || (p - clean.back()).norm() > tolerance) clean.push_back(p);
      while (clean.size() > 1 && (clean.front() - clean.back()).norm() <= tolerance) clean.pop_back();
      if (clean.size() < 3) continue;
      const double A = polygon_area(clean, na);
      if (A > best_area) {
        best_area = A;
        polygon = clean;
        normal_ab = na;
      }
    }
  }
  area = best_area;
  return best_area > 0;
}

std::vector<int> fragment_labels(int num_bodies, const std::vector<Bond>& bonds) {
  std::vector<int> parent(num_bodies);
  std::iota(parent.begin(), parent.end(), 0);
  auto find = [&](int x) {
    while (parent[x] != x) x = parent[x] = parent[parent[x]];
    return x;
  };
  for (const Bond& bond : bonds)
    if (bond.active()) {
      const int ra = find(bond.a), rb = find(bond.b);
      if (ra != rb) parent[std::max(ra, rb)] = std::min(ra, rb);
    }
  std::vector<int> label(num_bodies, -1), root_label(num_bodies, -1);
  int next = 0;
  for (int i = 0; i < num_bodies; ++i) {
    const int r = find(i);
    if (root_label[r] < 0) root_label[r] = next++;
    label[i] = root_label[r];
  }
  return label;
}

}  // namespace grainbreak

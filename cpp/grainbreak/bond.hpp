// Cohesive bonds between subgrains that share a face (MODEL.md §5, LMGC90 IQS_MOHR_DS_CLB semantics).
#pragma once
#include <vector>

#include "grainbreak/local_solver.hpp"

namespace grainbreak {

struct ConvexShape;

// One bond point: a material point of both bodies carrying the area S of its share of the face.
struct BondPoint {
  Vec3 local_a = Vec3::Zero();  // in body A's frame
  Vec3 local_b = Vec3::Zero();  // in body B's frame
  double area = 0;              // S = A / (number of points of the bond)
  bool intact = true;
  Vec3 impulse = Vec3::Zero();  // world impulse of the last step (warm start and output)
  ContactStatus status = ContactStatus::stick;
};

struct Bond {
  int a = -1, b = -1;
  Vec3 normal_a = Vec3::UnitZ();  // unit normal from A to B in A's frame (the shared face's)
  double cohesion_n = 0;          // tensile strength c_n, Pa
  double cohesion_t = 0;          // shear strength at zero normal stress c_t, Pa
  double area = 0;                // shared face area A
  // Elastic-brittle bond (docs/design.md, Bonds): normal and tangential stiffness per unit area,
  // N/m^3; 0 for a rigid bond (the default, the paper's model).
  double stiffness_n = 0, stiffness_t = 0;
  bool elastic() const { return stiffness_n > 0; }
  std::vector<BondPoint> points;
  int intact_points() const {
    int n = 0;
    for (const BondPoint& p : points) n += p.intact;
    return n;
  }
  // A bond with no intact point hands its pair back to detection.
  bool active() const { return intact_points() > 0; }
};

// The face the two shapes share (anti-parallel coplanar faces whose polygons overlap), as the
// overlap polygon's vertices in world coordinates and its area. Returns false if there is none.
// `tolerance` is a length: how far apart the planes may be.
bool shared_face(const ConvexShape& a, const Pose& pose_a, const ConvexShape& b, const Pose& pose_b,
                 double tolerance, std::vector<Vec3>& polygon, Vec3& normal_ab, double& area);

// Fragments: connected sets of bodies linked by intact bond points. Returns one label per body
// (labels numbered from 0 in order of first body).
std::vector<int> fragment_labels(int num_bodies, const std::vector<Bond>& bonds);

}  // namespace grainbreak

// Body construction from vertices, and effective inverse masses under imposed velocities.
#include "grainbreak/body.hpp"

#include <cstdio>

#include <Eigen/Eigenvalues>
#include <cmath>

namespace grainbreak {

BodyModel make_body_model(const std::vector<Vec3>& world_vertices, double density, bool fixed,
                          const std::string& what, BodyState& state) {
  if (!std::isfinite(density) || density < 0 || (!fixed && density == 0))
    throw InputError(what + ": density must be finite and > 0, got " + std::to_string(density));
  if (!world_vertices.empty()) {
    Vec3 lo = world_vertices[0], hi = world_vertices[0];
    for (const Vec3& v : world_vertices) lo = lo.cwiseMin(v), hi = hi.cwiseMax(v);
    const double size = (hi - lo).norm();
    if (size < kMinimumBodySize) {
      char buf[160];
      std::snprintf(buf, sizeof buf, ": size (bounding-box diagonal) %.3g m is below the smallest supported, %.3g m",
                    size, kMinimumBodySize);
      throw InputError(what + buf);
    }
  }
  const HullMesh hull = convex_hull(world_vertices, what);
  const MassProperties mp = mass_properties(hull);

  // Principal frame: eigenvectors of the inertia tensor, made right-handed.
  Eigen::SelfAdjointEigenSolver<Mat3> eig(mp.inertia);
  Mat3 R = eig.eigenvectors();
  if (R.determinant() < 0) R.col(2) = -R.col(2);

  HullMesh local = hull;
  for (Vec3& p : local.vertices) p = R.transpose() * (p - mp.centroid);

  BodyModel model;
  model.shape = make_convex_shape(local);
  model.density = density;
  model.fixed = fixed;
  model.mass = density * mp.volume;
  model.inertia = density * eig.eigenvalues();
  state = BodyState();
  state.position = mp.centroid;
  state.orientation = Quat(R).normalized();
  return model;
}

InverseMass inverse_mass(const BodyModel& model, const BodyDrive& drive, const Mat3& rotation) {
  InverseMass inv;
  if (model.fixed) return inv;
  for (int k = 0; k < 3; ++k) inv.linear[k] = drive.imposed[k] ? 0.0 : 1.0 / model.mass;
  const Mat3 inertia = rotation * model.inertia.asDiagonal() * rotation.transpose();
  // Angular part: inverse of the inertia restricted to the free world components.
  int free_idx[3], nfree = 0;
  for (int k = 0; k < 3; ++k)
    if (!drive.imposed[3 + k]) free_idx[nfree++] = k;
  if (nfree == 3) {
    inv.angular = rotation * model.inertia.cwiseInverse().asDiagonal() * rotation.transpose();
  } else if (nfree > 0) {
    Eigen::MatrixXd sub(nfree, nfree);
    for (int i = 0; i < nfree; ++i)
      for (int j = 0; j < nfree; ++j) sub(i, j) = inertia(free_idx[i], free_idx[j]);
    const Eigen::MatrixXd subinv = sub.inverse();
    for (int i = 0; i < nfree; ++i)
      for (int j = 0; j < nfree; ++j) inv.angular(free_idx[i], free_idx[j]) = subinv(i, j);
  }
  return inv;
}

}  // namespace grainbreak

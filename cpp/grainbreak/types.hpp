// Basic fixed-size types shared by the whole core.
#pragma once
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstdint>
#include <stdexcept>
#include <string>

namespace grainbreak {

using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;
using Quat = Eigen::Quaterniond;
using Vec6 = Eigen::Matrix<double, 6, 1>;

// Rigid placement of a body frame: world point = x + R * local point.
struct Pose {
  Vec3 x = Vec3::Zero();
  Mat3 R = Mat3::Identity();
};

// Every error the core raises on bad input; the message names the culprit.
struct InputError : std::invalid_argument {
  using std::invalid_argument::invalid_argument;
};

// A numerical failure during a simulation (NaN, divergence); the message names the step.
struct NumericalError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

}  // namespace grainbreak

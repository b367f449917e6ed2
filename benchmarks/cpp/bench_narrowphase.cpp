// Narrow-phase timing: ns per collide() call on random pairs, per shape kind and configuration.
// Pairs are placed and classified with the exact (CGAL) distance. Prints figures only (median of
// repeats); it asserts nothing about speed. Usage: bench_narrowphase [kind filter] [configuration filter] [sweeps]
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <string>
#include <vector>

#include "grainbreak/convex_shape.hpp"
#include "grainbreak/narrow_phase.hpp"
#include "grainbreak/reference_cgal.hpp"

using namespace grainbreak;

namespace {

ConvexShape shape_of(const std::vector<Vec3>& points) { return make_convex_shape(convex_hull(points, "bench shape")); }

ConvexShape tetrahedron() {
  return shape_of({Vec3(1, 1, 1), Vec3(1, -1, -1), Vec3(-1, 1, -1), Vec3(-1, -1, 1)});
}

ConvexShape box() {
  std::vector<Vec3> p;
  for (double x : {-0.5, 0.5})
    for (double y : {-0.4, 0.4})
      for (double z : {-0.3, 0.3}) p.emplace_back(x, y, z);
  return shape_of(p);
}

ConvexShape random_polyhedron(std::mt19937_64& rng) {
  // 10 points on a sphere: all of them are hull vertices.
  std::normal_distribution<double> normal;
  std::vector<Vec3> p;
  for (int i = 0; i < 10; ++i) p.push_back(Vec3(normal(rng), normal(rng), normal(rng)).normalized() * 0.6);
  return shape_of(p);
}

Mat3 random_rotation(std::mt19937_64& rng) {
  std::normal_distribution<double> normal;
  return Quat(normal(rng), normal(rng), normal(rng), normal(rng)).normalized().toRotationMatrix();
}

std::vector<Vec3> world_vertices(const ConvexShape& s, const Pose& pose) {
  std::vector<Vec3> w;
  for (const Vec3& v : s.vertices) w.push_back(pose.x + pose.R * v);
  return w;
}

struct Pair {
  Pose a, b;
};

// Outcome of a placement, from the exact (CGAL) distance.
enum Outcome { BeyondAlert, Near, Overlapping };

// Random orientations; B approaches A along a random direction until they touch (bisection on
// the exact distance), then backs off by a random amount in [-0.02, 0.15] (negative: pushed in).
Pair make_pair(const ConvexShape& a, const ConvexShape& b, std::mt19937_64& rng) {
  std::normal_distribution<double> normal;
  std::uniform_real_distribution<double> back_off(-0.02, 0.15);
  while (true) {
    Pair p;
    p.a.R = random_rotation(rng);
    p.b.R = random_rotation(rng);
    p.a.x = Vec3(normal(rng), normal(rng), normal(rng));
    const Vec3 u = Vec3(normal(rng), normal(rng), normal(rng)).normalized();
    const Vec3 centre = p.a.x + 0.2 * Vec3(normal(rng), normal(rng), normal(rng));
    const std::vector<Vec3> wa = world_vertices(a, p.a);
    auto distance_at = [&](double t) {
      Pose pb = p.b;
      pb.x = centre - t * u;
      return reference_distance(wa, world_vertices(b, pb)).distance;
    };
    if (distance_at(0) > 0) continue;  // the centres must overlap
    double inside = 0, outside = 4;
    for (int k = 0; k < 16; ++k) {
      const double mid = 0.5 * (inside + outside);
      (distance_at(mid) > 0 ? outside : inside) = mid;
    }
    p.b.x = centre - (outside + back_off(rng)) * u;
    return p;
  }
}

Outcome outcome(const ConvexShape& a, const ConvexShape& b, const Pair& p, double alert) {
  const double d = reference_distance(world_vertices(a, p.a), world_vertices(b, p.b)).distance;
  return d > alert ? BeyondAlert : d > 0 ? Near : Overlapping;
}

// Median over repeats of the mean ns per collide() call; also counts the contacts found.
double time_pairs(const ConvexShape& a, const ConvexShape& b, const std::vector<Pair>& pairs, double alert,
                  int sweeps, int& contacts) {
  std::vector<double> ns;
  for (int repeat = 0; repeat < 9; ++repeat) {
    contacts = 0;
    Manifold m;
    const auto start = std::chrono::steady_clock::now();
    for (int sweep = 0; sweep < sweeps; ++sweep)
      for (const Pair& p : pairs) contacts += collide(a, p.a, b, p.b, alert, m) ? m.count : 0;
    const auto stop = std::chrono::steady_clock::now();
    ns.push_back(std::chrono::duration<double, std::nano>(stop - start).count() / (double(sweeps) * pairs.size()));
    contacts /= sweeps;
  }
  std::sort(ns.begin(), ns.end());
  return ns[ns.size() / 2];
}

}  // namespace

// Optional arguments: substrings that select the shape kinds and configurations, number of sweeps.
int main(int argc, char** argv) {
  const std::string kind_filter = argc > 1 ? argv[1] : "", configuration_filter = argc > 2 ? argv[2] : "";
  const int sweeps = argc > 3 ? std::max(1, std::atoi(argv[3])) : 20;
  std::mt19937_64 rng(12345);
  const double alert = 0.05;
  const int count = 200;
  struct Kind {
    std::string name;
    ConvexShape a, b;
  };
  std::vector<Kind> kinds;
  kinds.push_back({"tetrahedron-tetrahedron", tetrahedron(), tetrahedron()});
  kinds.push_back({"box-box", box(), box()});
  kinds.push_back({"random10-random10", random_polyhedron(rng), random_polyhedron(rng)});
  const char* outcome_names[3] = {"separated beyond alert", "near (0 < distance <= alert)", "overlapping"};
  std::printf("collide(): median of 9 repeats of %d sweeps over %d random pairs per row, alert %.2f, shapes of size ~1\n",
              sweeps, count, alert);
  std::printf("%-26s %-30s %10s %12s\n", "shapes", "configuration (exact)", "ns/pair", "points/pair");
  for (const Kind& k : kinds) {
    if (k.name.find(kind_filter) == std::string::npos) continue;
    std::vector<Pair> pairs[3];
    while (pairs[0].size() < size_t(count) || pairs[1].size() < size_t(count) || pairs[2].size() < size_t(count)) {
      const Pair p = make_pair(k.a, k.b, rng);
      std::vector<Pair>& bin = pairs[outcome(k.a, k.b, p, alert)];
      if (bin.size() < size_t(count)) bin.push_back(p);
    }
    for (int o = 0; o < 3; ++o) {
      if (std::string(outcome_names[o]).find(configuration_filter) == std::string::npos) continue;
      int contacts = 0;
      const double ns = time_pairs(k.a, k.b, pairs[o], alert, sweeps, contacts);
      std::printf("%-26s %-30s %10.1f %12.2f\n", k.name.c_str(), outcome_names[o], ns, double(contacts) / count);
    }
  }
  return 0;
}

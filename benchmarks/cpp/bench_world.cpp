// Benchmark of a World step on lattices of resting boxes: detection cost per body (1k, 4k, 16k
// bodies) and NLGS cost per contact-point update. Prints figures; asserts nothing.
//
//   bench_world [steps=20] [repeats=5]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <vector>

#include "grainbreak/world.hpp"

using namespace grainbreak;

namespace {

std::vector<Vec3> box(const Vec3& c, const Vec3& h) {
  std::vector<Vec3> v;
  for (int k = 0; k < 8; ++k)
    v.push_back(c + Vec3((k & 1) ? h.x() : -h.x(), (k & 2) ? h.y() : -h.y(), (k & 4) ? h.z() : -h.z()));
  return v;
}

// Columns of 4 touching cubes (edge 0.1 m) on a fixed floor, columns 0.02 m apart.
World lattice(int bodies) {
  WorldSettings s;
  s.dt = 1e-3;
  s.friction = 0.5;
  s.alert = 5e-3;
  World w(s);
  const int columns = bodies / 4;
  const int side = int(std::ceil(std::sqrt(double(columns))));
  const double pitch = 0.12, size = 0.1;
  w.add_polyhedron(box(Vec3(0.5 * side * pitch, 0.5 * side * pitch, -0.5), Vec3(side * pitch, side * pitch, 0.5)), 0, Vec3::Zero(), Vec3::Zero(), true, "floor");
  for (int c = 0; c < columns; ++c)
    for (int k = 0; k < 4; ++k)
      w.add_polyhedron(box(Vec3((c % side) * pitch, (c / side) * pitch, (k + 0.5) * size), Vec3::Constant(0.5 * size)),
                       2600, Vec3::Zero(), Vec3::Zero(), false, "grain");
  return w;
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
  const int steps = argc > 1 ? std::atoi(argv[1]) : 20;
  const int repeats = argc > 2 ? std::atoi(argv[2]) : 5;
  std::printf("%8s %9s %10s %14s %12s %8s %16s\n", "bodies", "contacts", "detect_ms", "detect_ns/body",
              "solve_ms", "sweeps", "ns/point-update");
  for (int bodies : {1024, 4096, 16384}) {
    std::vector<double> detect, solve, per_update;
    int contacts = 0;
    double sweeps = 0;
    for (int r = 0; r < repeats; ++r) {
      World w = lattice(bodies);
      w.step();  // first step: cold start
      double d = 0, s = 0, updates = 0, it = 0;
      for (int k = 0; k < steps; ++k) {
        const StepStats& st = w.step();
        d += st.detection_seconds + st.assembly_seconds;
        s += st.solver_seconds;
        updates += double(st.contacts) * std::max(st.iterations, 1);
        it += st.iterations;
        contacts = st.contacts;
      }
      detect.push_back(d / steps);
      solve.push_back(s / steps);
      per_update.push_back(s / std::max(updates, 1.0));
      sweeps = it / steps;
    }
    std::printf("%8d %9d %10.3f %14.1f %12.3f %8.1f %16.1f\n", bodies + 1, contacts, 1e3 * median(detect),
                1e9 * median(detect) / (bodies + 1), 1e3 * median(solve), sweeps, 1e9 * median(per_update));
  }
  return 0;
}

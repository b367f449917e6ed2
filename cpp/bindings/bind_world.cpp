// Bindings of the World: bodies, drives, stepping and outputs as numpy arrays.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include <cmath>
#include <cstdio>

#include "bindings.hpp"
#include "grainbreak/world.hpp"

namespace py = pybind11;
using namespace grainbreak;

namespace grainbreak_bindings {

namespace {

using RowMatrixX4d = Eigen::Matrix<double, Eigen::Dynamic, 4, Eigen::RowMajor>;

// A 3-sequence whose entries may be None (free component); sets mask and values.
void parse_components(const py::object& obj, const char* name, int offset, std::array<bool, 6>& mask, Vec6& value) {
  if (obj.is_none()) return;
  const py::sequence seq = obj.cast<py::sequence>();
  if (seq.size() != 3) throw InputError(std::string("impose_velocity: ") + name + " must have 3 components (None for free)");
  for (int k = 0; k < 3; ++k) {
    if (seq[k].is_none()) continue;
    mask[offset + k] = true;
    value[offset + k] = seq[k].cast<double>();
  }
}

template <typename F>
RowMatrixX3d per_body(const World& w, F f) {
  RowMatrixX3d out(w.num_bodies(), 3);
  for (int i = 0; i < w.num_bodies(); ++i) out.row(i) = f(w.state(i)).transpose();
  return out;
}

py::object convergence_warning;

}  // namespace

void bind_world(py::module_& m) {
  m.def(
      "broad_phase_pairs",
      [](const Eigen::Ref<const RowMatrixX3d>& lo, const Eigen::Ref<const RowMatrixX3d>& hi) {
        if (lo.rows() != hi.rows()) throw InputError("broad_phase_pairs: lo and hi differ in length");
        std::vector<Aabb> boxes(lo.rows());
        for (Eigen::Index i = 0; i < lo.rows(); ++i) boxes[i] = Aabb{lo.row(i).transpose(), hi.row(i).transpose()};
        BroadPhase bp;
        std::vector<std::pair<int, int>> pairs;
        bp.find_pairs(boxes, [](int, int) { return false; }, pairs);
        Eigen::Matrix<int, Eigen::Dynamic, 2, Eigen::RowMajor> out(pairs.size(), 2);
        for (size_t k = 0; k < pairs.size(); ++k) out.row(k) << pairs[k].first, pairs[k].second;
        return out;
      },
      py::arg("lo"), py::arg("hi"), "Pairs (i < j) of overlapping boxes (#N by 3 corners) found by the broad phase.");

  convergence_warning = py::reinterpret_steal<py::object>(
      PyErr_NewException("grainbreak._core.ConvergenceWarning", PyExc_RuntimeWarning, nullptr));
  m.attr("ConvergenceWarning") = convergence_warning;

  py::class_<World>(m, "World", "Bodies, contacts and the Moreau-Jean time step (MODEL.md §2-§6).")
      .def(py::init([](double dt, const Vec3& gravity, double theta, double friction, py::object alert,
                       double tolerance, int max_iterations, const std::string& breaking) {
             WorldSettings s;
             s.breaking = breaking_rule(breaking);
             s.dt = dt;
             s.gravity = gravity;
             s.theta = theta;
             s.friction = friction;
             s.alert = alert.is_none() ? -1.0 : alert.cast<double>();
             if (!alert.is_none() && !(s.alert >= 0)) throw InputError("World: alert must be >= 0");
             s.solver.tolerance = tolerance;
             s.solver.max_iterations = max_iterations;
             return World(s);
           }),
           py::arg("dt"), py::arg("gravity") = Vec3(0, 0, -9.81), py::arg("theta") = 0.5, py::arg("friction") = 0.3,
           py::arg("alert") = py::none(), py::arg("tolerance") = 1e-4, py::arg("max_iterations") = 1000,
           py::arg("breaking") = "status",
           "dt: step (s); gravity (m/s^2); theta in [1/2, 1]; friction: default Coulomb coefficient; "
           "alert: detection distance (m), default 5% of the median body radius; tolerance and "
           "max_iterations of the NLGS solver (MODEL.md §6 error, sweeps); breaking: when an intact "
           "bond point breaks, 'status' (its converged status is not stick: LMGC90's rule, the default) "
           "or 'motion' (also the bodies separate or slip there) (MODEL.md §5).")
      .def_property_readonly("breaking", [](const World& w) { return std::string(breaking_rule_name(w.settings().breaking)); },
                             "The bond breaking rule: 'status' or 'motion'.")
      .def(
          "add_polyhedron",
          [](World& w, const Eigen::Ref<const RowMatrixX3d>& vertices, double density, const Vec3& velocity,
             const Vec3& angular_velocity, bool fixed, const std::string& material) {
            return w.add_polyhedron(to_points(vertices), density, velocity, angular_velocity, fixed, material);
          },
          py::arg("vertices"), py::arg("density"), py::arg("velocity") = Vec3::Zero(),
          py::arg("angular_velocity") = Vec3::Zero(), py::arg("fixed") = false, py::arg("material") = "default",
          "Convex hull of #V by 3 world-space vertices as a rigid body; returns its index.")
      .def(
          "add_box",
          [](World& w, const Vec3& center, const Vec3& half, py::object density, bool fixed, const Vec3& velocity,
             const std::string& material) {
            if (density.is_none() && !fixed) throw InputError("add_box: density is required unless fixed=True");
            if (!(half.array() > 0).all() || !half.allFinite())
              throw InputError("add_box: half_extents must be finite and > 0");
            std::vector<Vec3> corners;
            for (int k = 0; k < 8; ++k)
              corners.push_back(center + Vec3((k & 1) ? half.x() : -half.x(), (k & 2) ? half.y() : -half.y(),
                                              (k & 4) ? half.z() : -half.z()));
            return w.add_polyhedron(corners, density.is_none() ? 0.0 : density.cast<double>(), velocity,
                                    Vec3::Zero(), fixed, material);
          },
          py::arg("center"), py::arg("half_extents"), py::arg("density") = py::none(), py::arg("fixed") = false,
          py::arg("velocity") = Vec3::Zero(), py::arg("material") = "default",
          "Axis-aligned box; density required unless fixed. Returns its index.")
      .def(
          "impose_velocity",
          [](World& w, int body, py::object linear, py::object angular) {
            std::array<bool, 6> mask{};
            Vec6 value = Vec6::Zero();
            parse_components(linear, "linear", 0, mask, value);
            parse_components(angular, "angular", 3, mask, value);
            w.impose_velocity(body, mask, value);
          },
          py::arg("body"), py::arg("linear") = py::none(), py::arg("angular") = py::none(),
          "Impose world-frame velocity components; None (or a None entry) leaves a component free, "
          "(0, 0, 0) locks it. Replaces any earlier imposition.")
      .def(
          "apply_force", [](World& w, int body, const Vec3& force, const Vec3& torque) { w.apply_force(body, force, torque); },
          py::arg("body"), py::arg("force"), py::arg("torque") = Vec3::Zero(),
          "External force (N) at the centre of mass and torque (N m), world frame, kept until changed.")
      .def("set_solver", &World::set_solver, py::arg("tolerance"), py::arg("max_iterations"))
      .def("set_pair_friction", &World::set_pair_friction, py::arg("material_a"), py::arg("material_b"), py::arg("mu"),
           "Coulomb coefficient between two materials (as LMGC90's contact-behaviour tables).")
      .def(
          "step",
          [](World& w, int n) {
            if (n < 0) throw InputError("step: n must be >= 0");
            int unconverged = 0;
            double worst = 0;
            long first = -1;
            {
              py::gil_scoped_release release;
              for (int k = 0; k < n; ++k) {
                const StepStats& s = w.step();
                if (!s.converged) {
                  if (first < 0) first = w.step_count();
                  ++unconverged;
                  worst = std::max(worst, s.error);
                }
              }
            }
            if (unconverged > 0) {
              char msg[256];
              std::snprintf(msg, sizeof msg,
                            "%d of %d steps did not converge (first: step %ld, worst error %.3g > tolerance %.3g)",
                            unconverged, n, first, worst, w.settings().solver.tolerance);
              if (PyErr_WarnEx(convergence_warning.ptr(), msg, 1) < 0) throw py::error_already_set();
            }
          },
          py::arg("n") = 1, "Advance n steps. A step that does not converge raises a ConvergenceWarning.")
      .def("reaction", &World::reaction, py::arg("body"), "Total contact force on a body over the last step (N).")
      .def(
          "contacts",
          [](const World& w) {
            const auto& recs = w.contacts();
            const py::ssize_t n = py::ssize_t(recs.size());
            py::array_t<int> a(n), b(n);
            py::array_t<int8_t> status(n);
            RowMatrixX3d point(n, 3), normal(n, 3), impulse(n, 3), t1(n, 3), t2(n, 3);
            py::array_t<double> gap(n);
            for (py::ssize_t k = 0; k < n; ++k) {
              const ContactRecord& r = recs[k];
              a.mutable_at(k) = r.body_a;
              b.mutable_at(k) = r.body_b;
              point.row(k) = r.point.transpose();
              normal.row(k) = r.normal.transpose();
              t1.row(k) = r.t1.transpose();
              t2.row(k) = r.t2.transpose();
              gap.mutable_at(k) = r.gap;
              impulse.row(k) = r.impulse.transpose();
              status.mutable_at(k) = int8_t(r.status);
            }
            py::dict d;
            d["body_a"] = a;
            d["body_b"] = b;
            d["point"] = point;
            d["normal"] = normal;
            d["tangent1"] = t1;
            d["tangent2"] = t2;
            d["gap"] = gap;
            d["impulse"] = impulse;
            d["status"] = status;
            return d;
          },
          "Contact points of the last step: body_a, body_b, point, normal (A to B), tangent1, tangent2, gap, "
          "impulse (n, t1, t2 in N s), status (0 open, 1 stick, 2 slide).")
      .def_property(
          "row_order_seed", [](const World& w) { return w.row_order_seed() < 0 ? py::object(py::none()) : py::int_(w.row_order_seed()); },
          [](World& w, py::object seed) {
            if (seed.is_none()) return w.set_row_order_seed(-1);
            const long long s = seed.cast<long long>();
            if (s < 0) throw InputError("World.row_order_seed must be None or an integer >= 0, got " + std::to_string(s));
            w.set_row_order_seed(s);
          },
          "None (default): each step's rows are solved in assembly order; an integer >= 0: in a random order "
          "drawn from (seed, step), the same on every platform (a robustness check of NLGS's path).")
      .def_property_readonly("solver_stats",
                             [](const World& w) {
                               const StepStats& s = w.stats();
                               py::dict d;
                               d["iterations"] = s.iterations;
                               d["error"] = s.error;
                               d["converged"] = s.converged;
                               d["contacts"] = s.contacts;
                               d["bond_points"] = s.bond_points;
                               d["broken_points"] = s.broken_points;
                               d["pairs_tested"] = s.pairs_tested;
                               d["detection_seconds"] = s.detection_seconds;
                               d["solver_seconds"] = s.solver_seconds;
                               return d;
                             })
      .def_property_readonly("time", &World::time)
      .def_property_readonly("step_count", &World::step_count)
      .def_property_readonly("dt", [](const World& w) { return w.settings().dt; })
      .def_property_readonly("alert", &World::alert)
      .def_property_readonly("num_bodies", &World::num_bodies)
      .def("__len__", &World::num_bodies)
      .def_property_readonly("positions", [](const World& w) { return per_body(w, [](const BodyState& s) { return s.position; }); })
      .def_property_readonly("velocities", [](const World& w) { return per_body(w, [](const BodyState& s) { return s.velocity; }); })
      .def_property_readonly("angular_velocities",
                             [](const World& w) { return per_body(w, [](const BodyState& s) { return s.angular_velocity; }); })
      .def_property_readonly("orientations",
                             [](const World& w) {
                               RowMatrixX4d out(w.num_bodies(), 4);
                               for (int i = 0; i < w.num_bodies(); ++i) {
                                 const Quat& q = w.state(i).orientation;
                                 out.row(i) << q.w(), q.x(), q.y(), q.z();
                               }
                               return out;
                             })
      .def_property_readonly("masses",
                             [](const World& w) {
                               py::array_t<double> out(w.num_bodies());
                               for (int i = 0; i < w.num_bodies(); ++i) out.mutable_at(i) = w.model(i).mass;
                               return out;
                             })
      .def_property_readonly("volumes",
                             [](const World& w) {
                               py::array_t<double> out(w.num_bodies());
                               for (int i = 0; i < w.num_bodies(); ++i) out.mutable_at(i) = w.model(i).shape.volume;
                               return out;
                             })
      .def(
          "inertia", [](const World& w, int i) { return Vec3(w.model(i).inertia); }, py::arg("body"),
          "Principal moments of inertia (kg m^2) of a body.")
      .def(
          "body_vertices",
          [](const World& w, int i) {
            const BodyModel& m = w.model(i);
            const BodyState& s = w.state(i);
            const Mat3 R = s.orientation.toRotationMatrix();
            RowMatrixX3d out(m.shape.vertices.size(), 3);
            for (size_t k = 0; k < m.shape.vertices.size(); ++k) out.row(k) = (s.position + R * m.shape.vertices[k]).transpose();
            return out;
          },
          py::arg("body"), "Current world-space vertices (#V by 3) of a body.")
      .def(
          "body_faces",
          [](const World& w, int i) {
            const ConvexShape& s = w.model(i).shape;
            std::vector<std::vector<int>> faces;
            for (int f = 0; f < s.num_faces(); ++f)
              faces.emplace_back(s.face_vertices.begin() + s.face_offsets[f], s.face_vertices.begin() + s.face_offsets[f + 1]);
            return faces;
          },
          py::arg("body"), "Polygonal faces of a body (lists of indices into body_vertices, CCW from outside).")
      .def(
          "add_bond",
          [](World& w, int a, int b, py::object cn, py::object ct, std::optional<double> kn, std::optional<double> kt) {
            if (cn.is_none())
              throw InputError("add_bond(" + std::to_string(a) + ", " + std::to_string(b) +
                               "): cohesion_t given without cohesion_n (cohesion_n is required)");
            return w.add_bond(a, b, cn.cast<double>(), ct.is_none() ? -1.0 : ct.cast<double>(), kn, kt);
          },
          py::arg("body_a"), py::arg("body_b"), py::arg("cohesion_n"), py::arg("cohesion_t") = py::none(),
          py::arg("stiffness_n") = py::none(), py::arg("stiffness_t") = py::none(),
          "Mohr-Coulomb cohesive bond on the face two bodies share (found geometrically; ValueError if "
          "none). cohesion_n: tensile strength (Pa); cohesion_t: shear strength at zero normal stress "
          "(Pa, default cohesion_n). One bond point per vertex of the shared face, each with its share "
          "of the area. stiffness_n, stiffness_t: normal and tangential stiffness per unit area (N/m^3) "
          "of an elastic-brittle bond; None: rigid (the default); stiffness_t defaults to "
          "stiffness_n / 2.5 (Poisson ratio 0.25). Returns the bond index.")
      .def(
          "bonds",
          [](const World& w) {
            std::vector<int> bond, a, b;
            std::vector<double> area, kn, kt;
            std::vector<bool> intact;
            std::vector<int8_t> status;
            std::vector<Vec3> point, impulse, normal;
            for (size_t k = 0; k < w.bonds().size(); ++k) {
              const Bond& bd = w.bonds()[k];
              const BodyState& sa = w.state(bd.a);
              const BodyState& sb = w.state(bd.b);
              const Mat3 Ra = sa.orientation.toRotationMatrix(), Rb = sb.orientation.toRotationMatrix();
              for (const BondPoint& p : bd.points) {
                bond.push_back(int(k));
                a.push_back(bd.a);
                b.push_back(bd.b);
                point.push_back(0.5 * (sa.position + Ra * p.local_a + sb.position + Rb * p.local_b));
                normal.push_back(Ra * bd.normal_a);
                area.push_back(p.area);
                kn.push_back(bd.elastic() ? bd.stiffness_n : INFINITY);
                kt.push_back(bd.elastic() ? bd.stiffness_t : INFINITY);
                intact.push_back(p.intact);
                status.push_back(int8_t(p.status));
                impulse.push_back(p.impulse);
              }
            }
            const size_t n = bond.size();
            RowMatrixX3d P(n, 3), N(n, 3), I(n, 3);
            py::array_t<bool> ok(n);
            for (size_t k = 0; k < n; ++k) {
              P.row(k) = point[k].transpose();
              N.row(k) = normal[k].transpose();
              I.row(k) = impulse[k].transpose();
              ok.mutable_at(k) = intact[k];
            }
            py::dict d;
            d["bond"] = py::array_t<int>(n, bond.data());
            d["body_a"] = py::array_t<int>(n, a.data());
            d["body_b"] = py::array_t<int>(n, b.data());
            d["point"] = P;
            d["normal"] = N;
            d["area"] = py::array_t<double>(n, area.data());
            d["stiffness_n"] = py::array_t<double>(n, kn.data());
            d["stiffness_t"] = py::array_t<double>(n, kt.data());
            d["intact"] = ok;
            d["impulse"] = I;
            d["status"] = py::array_t<int8_t>(n, status.data());
            return d;
          },
          "Bond points: bond, body_a, body_b, point (world), normal (A to B), area S (m^2), stiffness_n and "
          "stiffness_t (N/m^3, inf for a rigid bond), intact, "
          "impulse (world, N s, on B) and status (0 open, 1 stick, 2 slide) of the last step.")
      .def("break_bond", &World::break_bond, py::arg("bond"),
           "Breaks every point of a bond by hand (irreversible).")
      .def_property_readonly("num_bonds", [](const World& w) { return int(w.bonds().size()); })
      .def(
          "fragment_labels",
          [](World& w) {
            const std::vector<int>& f = w.fragments();
            return py::array_t<int>(f.size(), f.data());
          },
          "Fragment label of every body: bodies connected by intact bond points share a label.")
      .def("is_fixed", [](const World& w, int i) { return w.model(i).fixed; }, py::arg("body"))
      .def_property_readonly("materials", &World::materials);
}

}  // namespace grainbreak_bindings

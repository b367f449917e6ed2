// Bindings of the World: bodies, drives, stepping and outputs as numpy arrays.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include <cmath>
#include <cstdio>

#include "bindings.hpp"
#include "grainbreak/force_ramp.hpp"
#include "grainbreak/row_problem.hpp"
#include "grainbreak/world.hpp"

namespace py = pybind11;
using namespace grainbreak;

namespace grainbreak_bindings {

namespace {

using RowMatrixX4d = Eigen::Matrix<double, Eigen::Dynamic, 4, Eigen::RowMajor>;

// A 3-sequence whose entries may be None (free component); sets mask and values.
StopCriterion parse_criterion(const std::string& name) {
  if (name == "velocity") return StopCriterion::velocity;
  if (name == "siconos") return StopCriterion::siconos;
  throw InputError("criterion must be 'velocity' or 'siconos', got '" + name + "'");
}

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
                       double tolerance, int max_iterations, const std::string& breaking, const std::string& criterion,
                       py::object reference_speed, bool polish, bool rigid_fragments,
                       const std::string& bond_impulses) {
             WorldSettings s;
             s.bond_impulses = bond_impulses_rule(bond_impulses);
             s.solver.polish = polish;
             s.rigid_fragments = rigid_fragments;
             s.breaking = breaking_rule(breaking);
             s.dt = dt;
             s.gravity = gravity;
             s.theta = theta;
             s.friction = friction;
             s.alert = alert.is_none() ? -1.0 : alert.cast<double>();
             if (!alert.is_none() && !(s.alert >= 0)) throw InputError("World: alert must be >= 0");
             s.solver.tolerance = tolerance;
             s.solver.max_iterations = max_iterations;
             s.solver.criterion = parse_criterion(criterion);
             s.reference_speed = reference_speed.is_none() ? 0.0 : reference_speed.cast<double>();
             if (!reference_speed.is_none() && !(s.reference_speed > 0))
               throw InputError("World: reference_speed must be > 0 (or None)");
             return World(s);
           }),
           py::arg("dt"), py::arg("gravity") = Vec3(0, 0, -9.81), py::arg("theta") = 0.5, py::arg("friction") = 0.3,
           py::arg("alert") = py::none(), py::arg("tolerance") = 1e-4, py::arg("max_iterations") = 1000,
           py::arg("breaking") = "status", py::arg("criterion") = "velocity", py::arg("reference_speed") = py::none(),
           py::arg("polish") = true,
           py::arg("rigid_fragments") = false, py::arg("bond_impulses") = "solver",
           "dt: step (s); gravity (m/s^2); theta in [1/2, 1]; friction: default Coulomb coefficient; "
           "alert: detection distance (m), default 5% of the median body radius; tolerance, "
           "max_iterations (sweeps) and criterion of the NLGS solver (MODEL.md §6): 'velocity' (the "
           "default: every point's velocity residual <= tolerance x V, V = reference_speed, default |g| dt, "
           "or without gravity the largest body speed) or 'siconos' (Siconos' normalised error, the fclib "
           "measure); "
           "breaking: when an intact bond point breaks, 'status' (its converged status is not stick: "
           "LMGC90's rule, the default) or 'motion' (also the bodies separate or slip there) (MODEL.md §5); "
           "polish: the stick polish and rest (default True; NLGS only, not where a row is a bond point: "
           "a sparse solve that brings bodies locked by their closed contacts to rest, kept where it lowers "
           "the error; docs/design.md, Stillness); "
           "rigid_fragments: solve every fragment of >= 2 free bodies as one rigid body and its bonds from "
           "a per-fragment problem (docs/design.md, Rigid fragments; default False: the coupled step); "
           "bond_impulses: which impulses of the intact rigid bond points the breaking rule reads, 'solver' "
           "(NLGS's, the default) or 'least_norm' (at the points that do not move, the unique impulses of least "
           "sum |r|^2 / (c_n S dt) in their Mohr-Coulomb cones with the step's body velocities: a decision "
           "independent of the solver's path; docs/design.md, Bonds).")
      .def_property_readonly("bond_impulses", [](const World& w) { return std::string(bond_impulses_name(w.settings().bond_impulses)); },
                             "Which bond impulses the breaking rule reads: 'solver' or 'least_norm'.")
      .def_property_readonly("rigid_fragments", [](const World& w) { return w.settings().rigid_fragments; },
                             "Whether steps solve fragments as rigid bodies (World(..., rigid_fragments=True)).")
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
      .def("set_mass", &World::set_mass, py::arg("body"), py::arg("mass"), py::arg("inertia") = py::none(),
           "Replaces a free body's mass (kg) and principal moments of inertia (3 values, kg m^2, in its "
           "principal frame; None: the current ones scaled with the mass). The shape and volume stay. "
           "InputError for a fixed body or a mass or moment that is not finite and > 0.")
      .def(
          "set_solver",
          [](World& w, std::optional<double> tolerance, std::optional<int> max_iterations, py::object criterion,
             py::object method, py::object polish) {
            std::optional<StopCriterion> c;
            if (!criterion.is_none()) c = parse_criterion(criterion.cast<std::string>());
            std::optional<SolverMethod> solver;
            if (!method.is_none()) {
              const std::string name = method.cast<std::string>();
              if (name != "nlgs" && name != "hybrid")
                throw InputError("set_solver: unknown solver method '" + name + "': expected 'nlgs' or 'hybrid'");
              solver = name == "hybrid" ? SolverMethod::hybrid : SolverMethod::nlgs;
            }
            w.set_solver(tolerance, max_iterations, c);
            if (solver) w.set_solver_method(*solver);
            if (!polish.is_none()) w.set_solver_polish(polish.cast<bool>());
          },
          py::arg("tolerance") = py::none(), py::arg("max_iterations") = py::none(), py::arg("criterion") = py::none(),
          py::arg("method") = py::none(), py::arg("polish") = py::none(),
          "Replaces the given solver settings (tolerance, max_iterations, criterion 'velocity' or "
          "'siconos', method 'nlgs' (sweeps) or 'hybrid' (NLGS, then semismooth Newton when NLGS "
          "stalls; max_iterations bounds both together; it stops on the same criterion), polish True or "
          "False (the stick polish, see World)); the others stay.")
      .def(
          "local_problem",
          [](const World& w) {
            if (w.rows().empty()) throw InputError("local_problem: the last step has no contact or bond point (step first)");
            std::vector<double> r;
            const FrictionProblemData p = row_problem(w.rows(), w.inverse_masses(), &r);
            const std::vector<double> u = velocity(p, r);
            const py::ssize_t n = py::ssize_t(w.rows().size());
            py::array_t<double> shift(n);
            py::array_t<int> a(n), b(n);
            py::array_t<double> basis({n, py::ssize_t(3), py::ssize_t(3)});
            for (py::ssize_t k = 0; k < n; ++k) {
              for (int i = 0; i < 3; ++i)
                for (int j = 0; j < 3; ++j) basis.mutable_at(k, i, j) = w.rows()[k].basis(i, j);
              shift.mutable_at(k) = w.rows()[k].shift;
              a.mutable_at(k) = w.rows()[k].a;
              b.mutable_at(k) = w.rows()[k].b;
            }
            py::dict d;
            d["row_ptr"] = py::array_t<int>(p.row_ptr.size(), p.row_ptr.data());
            d["col_index"] = py::array_t<int>(p.col_index.size(), p.col_index.data());
            d["values"] = py::array_t<double>(p.values.size(), p.values.data());
            d["q"] = py::array_t<double>(p.q.size(), p.q.data());
            d["mu"] = py::array_t<double>(p.mu.size(), p.mu.data());
            d["r"] = py::array_t<double>(r.size(), r.data());
            d["u"] = py::array_t<double>(u.size(), u.data());
            d["shift"] = shift;
            d["body_a"] = a;
            d["body_b"] = b;
            d["basis"] = basis;
            return d;
          },
          "The last step's problem u = W r + q over its points (bond points first, then contacts()'s), "
          "with its solution, as arrays: W in CSR (row_ptr, col_index, values; 3 rows per point, (n, t1, t2)), "
          "q, mu, r, u; bond points in shifted variables r~_n = r_n + shift (shift = c_n S h, 0 on contact "
          "points), q~ = q - W shift e_n, mu = c_t / c_n; body_a, body_b and basis (rows n, t1, t2, world) per point: "
          "r acts as +basis^T r on body_b and its opposite on body_a.")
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
      .def(
          "step_ramp",
          [](World& w, int body, double rate, long first, long last, const Vec3& direction, const Vec3& offset,
             double carried, bool scale_warm_start, bool stop_on_break, const std::vector<int>& kinetic_bodies) {
            ForceRamp ramp;
            ramp.kinetic_bodies = kinetic_bodies;
            ramp.body = body;
            ramp.rate = rate;
            ramp.direction = direction;
            ramp.offset = offset;
            ramp.carried = carried;
            ramp.scale_warm_start = scale_warm_start;
            ramp.stop_on_break = stop_on_break;
            RampStats s;
            {
              py::gil_scoped_release release;
              s = step_ramp(w, ramp, first, last);
            }
            py::dict d;
            d["last_step"] = s.last_step;
            d["unconverged"] = s.unconverged;
            d["worst_error"] = s.worst_error;
            d["sweeps"] = s.sweeps;
            d["peak_reaction"] = s.peak_reaction;
            d["broken_points"] = s.broken_points;
            d["least_norm_unsolved"] = s.least_norm_unsolved;
            d["kinetic_bound"] = s.kinetic_bound;
            return d;
          },
          py::arg("body"), py::arg("rate"), py::arg("first"), py::arg("last"),
          py::arg("direction") = Vec3(0, 0, -1), py::arg("offset") = Vec3::Zero(), py::arg("carried") = 0.0,
          py::arg("scale_warm_start") = true, py::arg("stop_on_break") = true,
          py::arg("kinetic_bodies") = std::vector<int>{},
          "Steps a linear force ramp on one body (force_ramp.hpp): before ramp step k = first ... last the "
          "body gets force offset + (rate k dt) direction (N), and with scale_warm_start (k > 1) "
          "warm_start_scale = (load + carried) / (load - rate dt + carried). Stops after a step where bond "
          "points broke when stop_on_break. No ConvergenceWarning: unconverged steps are counted. Returns "
          "last_step (the last k run), unconverged, worst_error, sweeps, peak_reaction (largest reaction on "
          "the body against direction, N, floored at 0), broken_points (of the last step), least_norm_unsolved "
          "(steps whose least-norm bond impulses did not converge, World(..., bond_impulses='least_norm')) and kinetic_bound: "
          "after the last step, an upper bound on kinetic_energy(kinetic_bodies) (J) whatever the order of its "
          "sums (KE + 1e-9 x (sum m v^2 + I_max w^2) / 2; 0 without kinetic_bodies).")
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
      .def_property("reuse_still_pairs", &World::reuse_still_pairs, &World::set_reuse_still_pairs,
                    "True (default): pairs whose two bodies have the same pose and inverse mass as at the last step, bit for bit (a still structure brought to rest by the stick polish), reuse its narrow phase and rows; exact (results are bit-identical with False). Never in the rigid-fragment step.")
      .def_property("threads", &World::threads, &World::set_threads,
                    "Threads of each step's detection and assembly (default 1; 0: the hardware's; the "
                    "count in use is read back). Results are bit-identical for every count; the solver's "
                    "sweep stays serial (docs/design.md, Threads). ValueError for a count < 0 or > 256.")
      .def_property("coloured_sweep", &World::coloured_sweep, &World::set_coloured_sweep,
                    "False (default): NLGS sweeps the rows in assembly order. True: colour by colour (no two "
                    "rows of a colour move the same body), a colour's rows at once on the World's threads: the "
                    "same bits for every thread count, but not those of the default order (docs/design.md, "
                    "Threads). NLGS on the coupled step only (step raises ValueError with the hybrid solver, "
                    "rigid_fragments or a row_order_seed). solver_stats['colours']: the last step's colours.")
      .def_property("warm_start_scale", &World::warm_start_scale, &World::set_warm_start_scale,
                    "Factor on the warm-start impulses of each step (default 1: the last step's impulses "
                    "as they are). A quasi-static load ramp sets it to the ratio of the load to come to the "
                    "last one's, so the warm start is the last solution scaled to the new load. Kept until changed.")
      .def_property_readonly("solver_stats",
                             [](const World& w) {
                               const StepStats& s = w.stats();
                               py::dict d;
                               d["iterations"] = s.iterations;
                               d["error"] = s.error;
                               d["converged"] = s.converged;
                               d["velocity_scale"] = s.velocity_scale;
                               d["warm_started"] = s.warm_started;
                               d["polishes"] = s.polishes;
                               d["factorizations"] = s.factorizations;
                               d["worst_contact"] = s.worst_contact;
                               d["contacts"] = s.contacts;
                               d["bond_points"] = s.bond_points;
                               d["broken_points"] = s.broken_points;
                               d["least_norm_points"] = s.least_norm_points;
                               d["least_norm_solved"] = s.least_norm_solved;
                               d["pairs_tested"] = s.pairs_tested;
                               d["pairs_reused"] = s.pairs_reused;
                               d["detection_seconds"] = s.detection_seconds;
                               d["assembly_seconds"] = s.assembly_seconds;
                               d["colours"] = w.colours();
                               d["solver_seconds"] = s.solver_seconds;
                               d["clusters"] = s.rigid.clusters;
                               d["global_rows"] = s.rigid.global_rows;
                               d["fast_path_clusters"] = s.rigid.fast_path_clusters;
                               d["fallback_clusters"] = s.rigid.fallback_clusters;
                               d["fallback_sweeps"] = s.rigid.fallback_sweeps;
                               d["global_converged"] = s.rigid.global_converged;
                               d["global_residual"] = s.rigid.global_residual;
                               d["fallback_hinges"] = s.rigid.fallback_hinges;
                               d["fallback_unconverged"] = s.rigid.fallback_unconverged;
                               d["worst_fallback_members"] = s.rigid.worst_fallback_members;
                               d["worst_fallback_intact"] = s.rigid.worst_fallback_intact;
                               d["worst_fallback_residual"] = s.rigid.worst_fallback_residual;
                               d["worst_fallback_hinge"] = s.rigid.worst_fallback_hinge;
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
      .def_property_readonly("materials", &World::materials)
      .def(
          "state",
          [](const World& w) {
            const int n = w.num_bodies();
            RowMatrixX3d position(n, 3), velocity(n, 3), angular(n, 3), force(n, 3), torque(n, 3);
            RowMatrixX4d orientation(n, 4);
            Eigen::Matrix<double, Eigen::Dynamic, 6, Eigen::RowMajor> imposed_value(n, 6);
            py::array_t<bool> imposed({py::ssize_t(n), py::ssize_t(6)});
            for (int i = 0; i < n; ++i) {
              const BodyState& s = w.state(i);
              const BodyDrive& d = w.drive(i);
              position.row(i) = s.position.transpose();
              orientation.row(i) << s.orientation.w(), s.orientation.x(), s.orientation.y(), s.orientation.z();
              velocity.row(i) = s.velocity.transpose();
              angular.row(i) = s.angular_velocity.transpose();
              force.row(i) = d.force.transpose();
              torque.row(i) = d.torque.transpose();
              imposed_value.row(i) = d.imposed_value.transpose();
              for (int k = 0; k < 6; ++k) imposed.mutable_at(i, k) = d.imposed[k];
            }
            std::vector<double> cn, ct;
            std::vector<int8_t> intact, status;
            std::vector<Vec3> impulse;
            for (const Bond& b : w.bonds()) {
              cn.push_back(b.cohesion_n);
              ct.push_back(b.cohesion_t);
              for (const BondPoint& p : b.points) {
                intact.push_back(p.intact);
                status.push_back(int8_t(p.status));
                impulse.push_back(p.impulse);
              }
            }
            RowMatrixX3d bond_impulse(impulse.size(), 3);
            for (size_t k = 0; k < impulse.size(); ++k) bond_impulse.row(k) = impulse[k].transpose();
            const World::WarmStartTable warm = w.warm_start();
            RowMatrixX3d warm_impulse(warm.impulse.size(), 3);
            RowMatrixX3d warm_point(warm.point.size(), 3);
            for (size_t k = 0; k < warm.impulse.size(); ++k) {
              warm_impulse.row(k) = warm.impulse[k].transpose();
              warm_point.row(k) = warm.point[k].transpose();
            }
            py::dict d;
            d["position"] = position;
            d["orientation"] = orientation;
            d["velocity"] = velocity;
            d["angular_velocity"] = angular;
            d["imposed"] = imposed;
            d["imposed_value"] = imposed_value;
            d["force"] = force;
            d["torque"] = torque;
            d["cohesion_n"] = py::array_t<double>(cn.size(), cn.data());
            d["cohesion_t"] = py::array_t<double>(ct.size(), ct.data());
            d["bond_intact"] = py::array_t<int8_t>(intact.size(), intact.data());
            d["bond_status"] = py::array_t<int8_t>(status.size(), status.data());
            d["bond_impulse"] = bond_impulse;
            d["warm_pair"] = py::array_t<uint64_t>(warm.pair.size(), warm.pair.data());
            d["warm_feature"] = py::array_t<uint64_t>(warm.feature.size(), warm.feature.data());
            d["warm_impulse"] = warm_impulse;
            d["warm_point"] = warm_point;
            d["time"] = w.time();
            d["step_count"] = w.step_count();
            d["tolerance"] = w.settings().solver.tolerance;
            d["max_iterations"] = w.settings().solver.max_iterations;
            d["warm_start_scale"] = w.warm_start_scale();
            return d;
          },
          "The whole mutable state as a dict of numpy arrays (checkpoints): per body (#B rows) position, "
          "orientation (w, x, y, z), velocity, angular_velocity, imposed (#B by 6 bool), imposed_value, "
          "force, torque; per bond cohesion_n, cohesion_t; per bond point (the order of bonds()) "
          "bond_intact, bond_status, bond_impulse; the warm-start table warm_pair, warm_feature, "
          "warm_impulse, warm_point; time, step_count, tolerance, max_iterations, warm_start_scale. restore() takes it back.")
      .def(
          "restore",
          [](World& w, const py::dict& d) {
            const auto get = [&](const char* key) {
              if (!d.contains(key)) throw InputError(std::string("restore: the state has no '") + key + "'");
              return py::object(d[key]);
            };
            const int n = w.num_bodies();
            const auto rows = [&](const char* key, Eigen::Index cols, Eigen::Index expected) {
              using M = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
              M m = get(key).cast<M>();
              if (m.rows() != expected || m.cols() != cols)
                throw InputError(std::string("restore: '") + key + "' must be " + std::to_string(expected) + " by " +
                                 std::to_string(cols) + ", got " + std::to_string(m.rows()) + " by " +
                                 std::to_string(m.cols()) + " (a World built differently?)");
              return m;
            };
            const auto position = rows("position", 3, n), orientation = rows("orientation", 4, n);
            const auto velocity = rows("velocity", 3, n), angular = rows("angular_velocity", 3, n);
            const auto imposed_value = rows("imposed_value", 6, n), force = rows("force", 3, n);
            const auto torque = rows("torque", 3, n), imposed = rows("imposed", 6, n);
            int points = 0;
            for (const Bond& b : w.bonds()) points += int(b.points.size());
            const Eigen::Index nb = Eigen::Index(w.bonds().size());
            const auto cn = rows("cohesion_n", 1, nb), ct = rows("cohesion_t", 1, nb);
            const auto intact = rows("bond_intact", 1, points), status = rows("bond_status", 1, points);
            const auto bond_impulse = rows("bond_impulse", 3, points);
            World::WarmStartTable warm;
            warm.pair = get("warm_pair").cast<std::vector<uint64_t>>();
            warm.feature = get("warm_feature").cast<std::vector<uint64_t>>();
            const auto warm_impulse = rows("warm_impulse", 3, Eigen::Index(warm.pair.size()));
            const auto warm_point = rows("warm_point", 3, Eigen::Index(warm.pair.size()));
            for (Eigen::Index k = 0; k < warm_impulse.rows(); ++k) {
              warm.impulse.push_back(warm_impulse.row(k).transpose());
              warm.point.push_back(warm_point.row(k).transpose());
            }
            for (int i = 0; i < n; ++i) {
              BodyState s;
              BodyDrive dr;
              s.position = position.row(i).transpose();
              s.orientation = Quat(orientation(i, 0), orientation(i, 1), orientation(i, 2), orientation(i, 3));
              s.velocity = velocity.row(i).transpose();
              s.angular_velocity = angular.row(i).transpose();
              for (int k = 0; k < 6; ++k) dr.imposed[k] = imposed(i, k) != 0;
              dr.imposed_value = imposed_value.row(i).transpose();
              dr.force = force.row(i).transpose();
              dr.torque = torque.row(i).transpose();
              w.restore_body(i, s, dr);
            }
            int k = 0;
            for (int b = 0; b < int(nb); ++b) {
              w.set_bond_cohesion(b, cn(b, 0), ct(b, 0));
              for (int p = 0; p < int(w.bonds()[b].points.size()); ++p, ++k) {
                const int st = int(status(k, 0));
                if (st < 0 || st > 2) throw InputError("restore: bond_status " + std::to_string(k) + " is not 0, 1 or 2");
                w.restore_bond_point(b, p, intact(k, 0) != 0, bond_impulse.row(k).transpose(), ContactStatus(st));
              }
            }
            w.restore_warm_start(warm);
            w.restore_clock(get("time").cast<double>(), get("step_count").cast<long>());
            w.set_solver(get("tolerance").cast<double>(), get("max_iterations").cast<int>());
            // Optional: states saved before the setting existed restore it to 1.
            w.set_warm_start_scale(d.contains("warm_start_scale") ? d["warm_start_scale"].cast<double>() : 1.0);
          },
          py::arg("state"),
          "Restores a state() taken from a World built the same way (same bodies and bonds in the same "
          "order): stepping on is then bit-identical. ValueError names a missing or misshapen entry.")
      .def("set_bond_cohesion", &World::set_bond_cohesion, py::arg("bond"), py::arg("cohesion_n"),
           py::arg("cohesion_t") = -1.0, "Sets a bond's strengths (Pa; cohesion_t < 0: equal to cohesion_n).");
}

}  // namespace grainbreak_bindings

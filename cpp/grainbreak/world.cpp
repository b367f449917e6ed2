// Moreau-Jean theta-scheme step: free velocities, detection at q_m, NLGS, update.
#include "grainbreak/world.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <new>
#include <numeric>

#include "grainbreak/row_problem.hpp"

namespace grainbreak {

namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

// Rotation by the world-frame vector phi (angle |phi| about phi/|phi|), applied before q.
Quat rotate(const Quat& q, const Vec3& phi) {
  const double angle = phi.norm();
  if (angle == 0) return q;
  return (Quat(Eigen::AngleAxisd(angle, phi / angle)) * q).normalized();
}

// Deterministic orthonormal tangents (t1, t2) with n x t1 = t2.
void tangent_basis(const Vec3& n, Vec3& t1, Vec3& t2) {
  // Frisvad-type construction, robust for every unit n (Duff et al. 2017, JCGT 6(1)).
  const double sign = std::copysign(1.0, n.z());
  const double a = -1.0 / (sign + n.z());
  const double b = n.x() * n.y() * a;
  t1 = Vec3(1.0 + sign * n.x() * n.x() * a, sign * b, -sign * n.x());
  t2 = Vec3(b, sign + n.y() * n.y() * a, -n.y());
  if (n.cross(t1).dot(t2) < 0) t2 = -t2;
}

uint64_t pair_key(int a, int b) { return (uint64_t(uint32_t(a)) << 32) | uint32_t(b); }

void require_finite(const Vec3& v, const std::string& what) {
  if (!v.allFinite()) throw InputError(what + " must be finite");
}

}  // namespace

BreakingRule breaking_rule(const std::string& name) {
  if (name == "status") return BreakingRule::status;
  if (name == "motion") return BreakingRule::motion;
  throw InputError("World: breaking must be 'status' or 'motion', got '" + name + "'");
}

const char* breaking_rule_name(BreakingRule rule) { return rule == BreakingRule::motion ? "motion" : "status"; }

BondImpulses bond_impulses_rule(const std::string& name) {
  if (name == "solver") return BondImpulses::solver;
  if (name == "least_norm") return BondImpulses::least_norm;
  throw InputError("World: bond_impulses must be 'solver' or 'least_norm', got '" + name + "'");
}

const char* bond_impulses_name(BondImpulses rule) { return rule == BondImpulses::least_norm ? "least_norm" : "solver"; }

World::World(const WorldSettings& s) : settings_(s) {
  if (!(s.dt > 0) || !std::isfinite(s.dt)) throw InputError("World: dt must be finite and > 0, got " + std::to_string(s.dt));
  if (!(s.theta >= 0.5 && s.theta <= 1.0)) throw InputError("World: theta must be in [1/2, 1], got " + std::to_string(s.theta));
  if (!(s.friction >= 0) || !std::isfinite(s.friction)) throw InputError("World: friction must be finite and >= 0, got " + std::to_string(s.friction));
  require_finite(s.gravity, "World: gravity");
  if (!std::isfinite(s.alert)) throw InputError("World: alert must be finite");
  if (s.breaking != BreakingRule::status && s.breaking != BreakingRule::motion)
    throw InputError("World: breaking must be 'status' or 'motion'");
  if (s.bond_impulses != BondImpulses::solver && s.bond_impulses != BondImpulses::least_norm)
    throw InputError("World: bond_impulses must be 'solver' or 'least_norm'");
  if (s.bond_impulses == BondImpulses::least_norm && s.rigid_fragments)
    throw InputError("World: bond_impulses='least_norm' is for the coupled step (rigid_fragments has its own min-norm bonds)");
  if (!std::isfinite(s.reference_speed)) throw InputError("World: reference_speed must be finite");
  set_solver(s.solver.tolerance, s.solver.max_iterations, s.solver.criterion);
  set_threads(s.threads);
  material_index("default");
}

void World::set_threads(int threads) {
  const int count = resolve_threads(threads, "World");
  settings_.threads = threads;
  if (count == 1) {
    pool_.reset();
    return;
  }
  if (!pool_) pool_ = std::make_unique<ThreadPool>();
  pool_->resize(count);
}

int World::check(int i) const {
  if (i < 0 || i >= num_bodies())
    throw InputError("unknown body index " + std::to_string(i) + " (the world has " + std::to_string(num_bodies()) + " bodies)");
  return i;
}

int World::material_index(const std::string& name) {
  for (size_t k = 0; k < material_names_.size(); ++k)
    if (material_names_[k] == name) return int(k);
  material_names_.push_back(name);
  return int(material_names_.size()) - 1;
}

void World::set_pair_friction(const std::string& ma, const std::string& mb, double mu) {
  if (!(mu >= 0) || !std::isfinite(mu))
    throw InputError("set_pair_friction(" + ma + ", " + mb + "): friction must be finite and >= 0");
  const int a = material_index(ma), b = material_index(mb);
  pair_friction_[{std::min(a, b), std::max(a, b)}] = mu;
  materials_checked_ = false;
}

void World::check_pair_materials() {
  // A pair coefficient for a material no body has is a typo more often than a plan: the first
  // step after the table or the bodies change says which (docs/design.md).
  std::vector<char> used(material_names_.size(), 0);
  for (const BodyModel& m : models_) used[m.material] = 1;
  for (const auto& [pair, mu] : pair_friction_)
    for (const int k : {pair.first, pair.second})
      if (!used[k]) {
        std::string known;
        for (size_t j = 0; j < used.size(); ++j)
          if (used[j]) known += (known.empty() ? "'" : ", '") + material_names_[j] + "'";
        throw InputError("set_pair_friction: no body has material '" + material_names_[k] +
                         "' (materials of the bodies: " + known + ")");
      }
  // The coefficients as a dense table: assembly looks one up per manifold and per bond.
  const size_t nm = material_names_.size();
  friction_table_.assign(nm * nm, settings_.friction);
  for (const auto& [pair, mu] : pair_friction_) {
    friction_table_[pair.first * nm + pair.second] = mu;
    friction_table_[pair.second * nm + pair.first] = mu;
  }
  material_of_.resize(models_.size());
  for (size_t i = 0; i < models_.size(); ++i) material_of_[i] = models_[i].material;
  materials_checked_ = true;
}

double World::pair_friction(int body_a, int body_b) const {
  const size_t nm = material_names_.size();
  if (materials_checked_ && friction_table_.size() == nm * nm && int(material_of_.size()) == num_bodies())
    return friction_table_[material_of_[body_a] * nm + material_of_[body_b]];
  const int a = models_[body_a].material, b = models_[body_b].material;
  const auto it = pair_friction_.find({std::min(a, b), std::max(a, b)});
  return it == pair_friction_.end() ? settings_.friction : it->second;
}

int World::add_polyhedron(const std::vector<Vec3>& vertices, double density, const Vec3& velocity,
                          const Vec3& angular_velocity, bool fixed, const std::string& material) {
  const std::string what = "body " + std::to_string(num_bodies());
  require_finite(velocity, what + ": velocity");
  require_finite(angular_velocity, what + ": angular_velocity");
  BodyState state;
  BodyModel model = make_body_model(vertices, density, fixed, what, state);
  model.material = material_index(material);
  if (!fixed) {
    state.velocity = velocity;
    state.angular_velocity = angular_velocity;
  }
  models_.push_back(std::move(model));
  default_alert_ = -1;
  materials_checked_ = false;
  states_.push_back(state);
  drives_.emplace_back();
  reactions_.push_back(Vec3::Zero());
  return num_bodies() - 1;
}

void World::impose_velocity(int body, const std::array<bool, 6>& imposed, const Vec6& value) {
  check(body);
  for (int k = 0; k < 6; ++k)
    if (imposed[k] && !std::isfinite(value[k]))
      throw InputError("impose_velocity: body " + std::to_string(body) + ": imposed values must be finite");
  drives_[body].imposed = imposed;
  drives_[body].imposed_value = value;
  // The imposed components hold from now on: the current velocity takes them too.
  for (int k = 0; k < 6; ++k) {
    if (!imposed[k]) {
      drives_[body].imposed_value[k] = 0;
    } else if (!models_[body].fixed) {
      (k < 3 ? states_[body].velocity[k] : states_[body].angular_velocity[k - 3]) = value[k];
    }
  }
}

void World::apply_force(int body, const Vec3& force, const Vec3& torque) {
  check(body);
  require_finite(force, "apply_force: body " + std::to_string(body) + ": force");
  require_finite(torque, "apply_force: body " + std::to_string(body) + ": torque");
  drives_[body].force = force;
  drives_[body].torque = torque;
}

void World::set_mass(int body, double mass, std::optional<Vec3> inertia) {
  check(body);
  const std::string what = "set_mass: body " + std::to_string(body);
  BodyModel& m = models_[body];
  if (m.fixed) throw InputError(what + " is fixed (infinite mass)");
  if (!(std::isfinite(mass) && mass > 0)) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.6g", mass);
    throw InputError(what + ": mass must be finite and > 0, got " + buf);
  }
  if (inertia && !(inertia->allFinite() && (inertia->array() > 0).all()))
    throw InputError(what + ": inertia must be 3 finite principal moments > 0");
  m.inertia = inertia ? *inertia : Vec3(m.inertia * (mass / m.mass));
  m.mass = mass;
  m.density = mass / m.shape.volume;
}

void World::set_solver(std::optional<double> tolerance, std::optional<int> max_iterations,
                       std::optional<StopCriterion> criterion) {
  if (tolerance && (!(*tolerance > 0) || !std::isfinite(*tolerance)))
    throw InputError("set_solver: tolerance must be finite and > 0, got " + std::to_string(*tolerance));
  if (max_iterations && *max_iterations < 1)
    throw InputError("set_solver: max_iterations must be >= 1, got " + std::to_string(*max_iterations));
  if (tolerance) settings_.solver.tolerance = *tolerance;
  if (max_iterations) settings_.solver.max_iterations = *max_iterations;
  if (criterion) settings_.solver.criterion = *criterion;
}

double World::velocity_scale() const {
  if (settings_.reference_speed > 0) return settings_.reference_speed;
  const double g = settings_.gravity.norm();
  if (g > 0) return g * settings_.dt;
  // No gravity: the largest free speed of a body point (velocities_ holds the free velocities).
  double V = 0;
  for (int i = 0; i < num_bodies(); ++i)
    if (!models_[i].fixed)
      V = std::max(V, velocities_[i].head<3>().norm() + velocities_[i].tail<3>().norm() * models_[i].shape.bounding_radius);
  return V;
}

double World::alert() const {
  if (settings_.alert >= 0) return settings_.alert;
  if (default_alert_ >= 0) return default_alert_;
  // Default: 5% of the median bounding radius of the movable bodies.
  std::vector<double> radii;
  for (const BodyModel& m : models_)
    if (!m.fixed) radii.push_back(m.shape.bounding_radius);
  if (radii.empty()) return 0;
  std::nth_element(radii.begin(), radii.begin() + radii.size() / 2, radii.end());
  default_alert_ = 0.05 * radii[radii.size() / 2];
  return default_alert_;
}

void World::detect(const std::vector<Pose>& poses, double alert) {
  const int n = num_bodies();
  // Bounding boxes at q_m, enlarged by half the alert distance on each body.
  boxes_.resize(n);
  parallel_for(n, 128, [&](size_t begin, size_t end) {
    for (size_t i = begin; i < end; ++i) {
      const Pose& p = poses[i];
      Vec3 lo = Vec3::Constant(INFINITY), hi = Vec3::Constant(-INFINITY);
      for (const Vec3& v : models_[i].shape.vertices) {
        const Vec3 w = p.x + p.R * v;
        lo = lo.cwiseMin(w);
        hi = hi.cwiseMax(w);
      }
      boxes_[i] = Aabb{lo - Vec3::Constant(0.5 * alert), hi + Vec3::Constant(0.5 * alert)};
    }
  });
  // Never tested: pairs that cannot move relative to each other (both immovable), and pairs inside
  // one fragment (held rigidly by intact bonds; docs/design.md explains the choice).
  const std::vector<int>& fragment = fragments();
  const auto skip = [&](int a, int b) { return fragment[a] == fragment[b] || (immovable(a) && immovable(b)); };
  // The grid's pairs by blocks of bodies, concatenated in block order: find_pairs' list.
  broad_phase_.build(boxes_);
  // One thread: one block, written straight into pairs_ (no copy).
  const int bodies_per_block = pool_ ? 512 : std::max(n, 1);
  const size_t blocks = (size_t(n) + bodies_per_block - 1) / bodies_per_block;
  pairs_.clear();
  if (blocks > 1 && pair_blocks_.size() < blocks) pair_blocks_.resize(blocks);
  parallel_for(blocks, 1, [&](size_t begin, size_t end) {
    for (size_t k = begin; k < end; ++k) {
      std::vector<std::pair<int, int>>& out = blocks > 1 ? pair_blocks_[k] : pairs_;
      out.clear();
      broad_phase_.grid_pairs(boxes_, skip, int(k) * bodies_per_block, std::min(n, int(k + 1) * bodies_per_block), out);
    }
  });
  if (blocks > 1)
    for (size_t k = 0; k < blocks; ++k) pairs_.insert(pairs_.end(), pair_blocks_[k].begin(), pair_blocks_[k].end());
  broad_phase_.large_pairs(boxes_, skip, pairs_);
  stats_.pairs_tested = int(pairs_.size());
  // The bodies' rotated vertices and normals, for a pre-test that skips the pairs collide() would
  // reject on a face plane (in a compressed oedometer most pairs the boxes give: docs/design.md,
  // Cost of a step).
  vertex_start_.resize(n + 1);
  face_start_.resize(n + 1);
  vertex_start_[0] = face_start_[0] = 0;
  for (int i = 0; i < n; ++i) {
    vertex_start_[i + 1] = vertex_start_[i] + models_[i].shape.vertices.size();
    face_start_[i + 1] = face_start_[i] + models_[i].shape.face_normals.size();
  }
  rotated_vertices_.resize(vertex_start_[n]);
  rotated_normals_.resize(face_start_[n]);
  spheres_.resize(n);
  parallel_for(n, 128, [&](size_t begin, size_t end) {
    for (size_t i = begin; i < end; ++i) {
      const ConvexShape& shape = models_[i].shape;
      spheres_[i] << poses[i].x, shape.bounding_radius;
      Vec3* rv = rotated_vertices_.data() + vertex_start_[i];
      Vec3* rn = rotated_normals_.data() + face_start_[i];
      for (size_t v = 0; v < shape.vertices.size(); ++v) rv[v] = poses[i].R * shape.vertices[v];
      for (size_t f = 0; f < shape.face_normals.size(); ++f) rn[f] = poses[i].R * shape.face_normals[f];
    }
  });
  const auto posed = [&](int i) {
    return PosedShape{&models_[i].shape, poses[i].x, rotated_vertices_.data() + vertex_start_[i],
                      rotated_normals_.data() + face_start_[i]};
  };
  // Each pair's manifold into its own entry of still_pairs_ (any thread), then gathered in pair order.
  still_pairs_.resize(pairs_.size());
  parallel_for(pairs_.size(), 64, [&](size_t begin, size_t end) {
    Manifold m;
    for (size_t i = begin; i < end; ++i) {
      const auto [a, b] = pairs_[i];
      // A still pair reuses the last step's manifold (still_pairs.hpp). Otherwise: bounding spheres
      // farther apart than alert (with the pre-test's margin), which collide() rejects first after
      // its change of frame (this test reads only a compact array), then a face plane, then collide().
      const int previous = still_pairs_.find(a, b, m);
      if (previous < 0) {
        const Vec3 d = spheres_[b].head<3>() - spheres_[a].head<3>();
        const double reach = spheres_[a][3] + spheres_[b][3];
        const double sphere_gap = alert + reach + 1e-12 * (d.norm() + reach);
        if (d.squaredNorm() > sphere_gap * sphere_gap || separated_by_face_plane(posed(a), posed(b), alert) ||
            !collide(models_[a].shape, poses[a], models_[b].shape, poses[b], alert, m))
          m.count = 0;
      }
      still_pairs_.set(i, a, b, m, previous);
    }
  });
  still_pairs_.finish();
  manifold_of_pair_.resize(pairs_.size());
  int count = 0;
  for (size_t i = 0; i < pairs_.size(); ++i) manifold_of_pair_[i] = still_pairs_.has_points(i) ? count++ : -1;
  manifolds_.resize(count);
  manifold_pairs_.resize(count);
  parallel_for(pairs_.size(), 512, [&](size_t begin, size_t end) {
    for (size_t i = begin; i < end; ++i) {
      const int k = manifold_of_pair_[i];
      if (k < 0) continue;
      manifolds_[k] = still_pairs_.manifold(i);
      manifold_pairs_[k] = pairs_[i];
    }
  });
  stats_.pairs_reused = still_pairs_.reused();
}

bool World::fill_row(ContactRow& row, int a, int b, const Mat3& C, const Vec3& point, double gap,
                     const std::vector<Pose>& poses, const std::vector<InverseMass>& inv) const {
  row.a = a;
  row.b = b;
  const Vec3 ra = point - poses[a].x, rb = point - poses[b].x;
  row.basis = C.transpose();
  for (int i = 0; i < 3; ++i) {
    row.arm_a.row(i) = ra.cross(C.col(i)).transpose();
    row.arm_b.row(i) = rb.cross(C.col(i)).transpose();
  }
  row.a_moves = !models_[a].fixed;
  row.b_moves = !models_[b].fixed;
  row.a_responds = inv[a].responds();
  row.b_responds = inv[b].responds();
  row.local.W = delassus_block(row, inv);
  // A point whose normal no free motion can change carries no impulse.
  if (!(row.local.W(0, 0) > 1e-300)) return false;
  row.bias = Vec3(std::max(0.0, gap) / settings_.dt, 0, 0);
  row.q = local_velocity(row, velocities_);
  return true;
}

void World::assemble_bonds(const std::vector<Pose>& poses, const std::vector<InverseMass>& inv) {
  const double h = settings_.dt, theta = settings_.theta;
  // Bond k's rows from bond_start_[k], one per point (filled on any thread), then the rows that
  // carry no impulse dropped in order.
  bond_start_.resize(bonds_.size() + 1);
  bond_start_[0] = 0;
  for (size_t k = 0; k < bonds_.size(); ++k) {
    const Bond& bond = bonds_[k];
    const bool assembled = bond.active() && !(immovable(bond.a) && immovable(bond.b));
    bond_start_[k + 1] = bond_start_[k] + (assembled ? int(bond.points.size()) : 0);
  }
  // rows_ (the buffer of two steps ago, still_pairs.hpp keep_rows) is only grown: a shrink and a
  // regrowth would construct the contact rows once more before they are written.
  const size_t total = size_t(bond_start_.back());
  if (rows_.size() < total) rows_.resize(total);
  bond_rows_.resize(total);
  bond_kept_.resize(total);
  parallel_for(bonds_.size(), 64, [&](size_t begin, size_t end) {
    for (size_t k = begin; k < end; ++k) {
      if (bond_start_[k + 1] == bond_start_[k]) continue;
      const Bond& bond = bonds_[k];
      const int a = bond.a, b = bond.b;
      const Vec3 n = poses[a].R * bond.normal_a;
      Mat3 C;
      Vec3 t1, t2;
      tangent_basis(n, t1, t2);
      C << n, t1, t2;
      const double mu_broken = pair_friction(a, b);
      for (size_t p = 0; p < bond.points.size(); ++p) {
        const BondPoint& bp = bond.points[p];
        const size_t slot = size_t(bond_start_[k]) + p;
        const Vec3 xa = poses[a].x + poses[a].R * bp.local_a;
        const Vec3 xb = poses[b].x + poses[b].R * bp.local_b;
        // A fresh row, as emplace_back() makes it (ContactRow is trivially destructible).
        ContactRow& row = *new (&rows_[slot]) ContactRow();
        bond_kept_[slot] = fill_row(row, a, b, C, 0.5 * (xa + xb), n.dot(xb - xa), poses, inv);
        if (!bond_kept_[slot]) continue;
        if (bp.intact) {
          // Intact: tension up to c_n S and the cone |tau| <= c_t + (c_t/c_n) sigma, on shifted variables.
          row.shift = bond.cohesion_n * bp.area * h;
          row.mu = bond.cohesion_t / bond.cohesion_n;
          if (bond.elastic()) {
            // Elastic joint r = -h k S delta_end, delta_end = delta_m + theta h u, with delta_m the
            // material points' relative displacement (0 at bonding): u + C r + delta_m/(theta h) = 0,
            // C = 1/(k S theta h^2). The same law then holds on u~ = (W + C) r + q + delta_m/(theta h).
            const double per_stiffness = 1.0 / (bp.area * theta * h * h);
            row.compliance_n = per_stiffness / bond.stiffness_n;
            row.compliance_t = per_stiffness / bond.stiffness_t;
            row.local.W.diagonal() += Vec3(row.compliance_n, row.compliance_t, row.compliance_t);
            const Vec3 bias = C.transpose() * (xb - xa) / (theta * h);
            row.q += bias - row.bias;
            row.bias = bias;
          }
        } else {
          row.mu = mu_broken;
        }
        row.local = make_local_problem(row.local.W, row.mu);
        row.r = C.transpose() * (warm_start_scale_ * bp.impulse);
        bond_rows_[slot] = {int(k), int(p)};
      }
    }
  });
  // A point whose normal no free motion can change carries no impulse: its row goes.
  size_t kept = 0;
  for (size_t i = 0; i < total; ++i) {
    if (!bond_kept_[i]) continue;
    if (kept != i) rows_[kept] = rows_[i], bond_rows_[kept] = bond_rows_[i];
    ++kept;
  }
  bond_rows_.resize(kept);  // rows_ from kept on: the contact rows' (assemble_contacts)
}

void World::assemble(const std::vector<Pose>& poses, const std::vector<InverseMass>& inv) {
  still_pairs_.keep_rows(rows_);
  warm_used_.assign(warm_.size(), 0);
  stats_.warm_started = 0;
  assemble_bonds(poses, inv);
  assemble_contacts(poses, inv);
}

void World::assemble_contacts(const std::vector<Pose>& poses, const std::vector<InverseMass>& inv) {
  // Points that two subgrains of one fragment share with the same other fragment (a grain's
  // corner resting on a plate is a vertex of several of its tetrahedra) are one contact: keep the
  // first, since the fragment moves rigidly. Only scenes with bonds pay for this.
  // At a point that several manifolds of one fragment pair share, the manifold with the most
  // points decides the normal: subgrains that touch the other fragment only at a vertex or along
  // an edge there (gap 0: a whole cone of normals separates them) would otherwise be given an
  // inclined side face's normal and wedge a broken grain's fragments against sliding along the
  // crack. Richer manifolds are assembled first (stable order, so the result is deterministic).
  const std::vector<int>& fragment = fragments();
  const size_t nm = manifolds_.size();
  std::vector<int>& order = manifold_order_;
  order.resize(nm);
  std::iota(order.begin(), order.end(), 0);
  if (!bonds_.empty()) {
    // Stable sort by decreasing point count (1 to 4): a counting sort.
    int starts[6] = {0, 0, 0, 0, 0, 0};
    for (size_t k = 0; k < nm; ++k) ++starts[5 - manifolds_[k].count];
    for (int c = 1; c < 6; ++c) starts[c] += starts[c - 1];  // starts[4 - count]: where that count begins
    for (size_t k = 0; k < nm; ++k) order[starts[4 - manifolds_[k].count]++] = int(k);
    // Each manifold's fragment pair as a dense index (sorted keys), its list emptied.
    fragment_pair_keys_.resize(nm);
    for (size_t k = 0; k < nm; ++k) {
      const int fa = fragment[manifold_pairs_[k].first], fb = fragment[manifold_pairs_[k].second];
      fragment_pair_keys_[k] = {pair_key(std::min(fa, fb), std::max(fa, fb)), int(k)};
    }
    std::sort(fragment_pair_keys_.begin(), fragment_pair_keys_.end());
    fragment_pair_of_.resize(nm);
    int lists = 0;
    for (size_t k = 0; k < fragment_pair_keys_.size(); ++k) {
      if (k > 0 && fragment_pair_keys_[k].first != fragment_pair_keys_[k - 1].first) ++lists;
      fragment_pair_of_[fragment_pair_keys_[k].second] = lists;
    }
    if (nm > 0) ++lists;
    if (int(fragment_pair_manifolds_.size()) < lists) fragment_pair_manifolds_.resize(lists);
    for (int l = 0; l < lists; ++l) fragment_pair_manifolds_[l].clear();
    // Each fragment pair's manifolds, in order.
    for (size_t j = 0; j < nm; ++j) fragment_pair_manifolds_[fragment_pair_of_[order[j]]].push_back(int(j));
    fragment_pairs_ = size_t(lists);
  }
  // Point p of manifold order[j] is slot s = slot_start_[j] + p (on the slot path, its row is
  // rows_[nb + s] until the kept rows move down). slot_record_: 0 a row (to build, or built), -1
  // none (the last step's had none, or it would carry no impulse), -2 a duplicate (not built).
  slot_start_.resize(nm + 1);
  slot_start_[0] = 0;
  for (size_t j = 0; j < nm; ++j) slot_start_[j + 1] = slot_start_[j] + manifolds_[order[j]].count;
  const size_t nb = bond_rows_.size();
  slot_record_.resize(size_t(slot_start_[nm]));
  const auto mark_rows = [&]() {
    for (size_t j = 0; j < nm; ++j)
      for (int p = 0; p < manifolds_[order[j]].count; ++p)
        slot_record_[slot_start_[j] + p] = still_pairs_.row(order[j], p) == -1 ? -1 : 0;
  };
  mark_rows();
  // The duplicate test: a point of a fragment pair that a kept point of the same pair, before it
  // in order, already holds is a duplicate (any thread: one fragment pair at a time).
  const auto mark_duplicates = [&]() {
    parallel_for(fragment_pairs_, 16, [&](size_t begin, size_t end) {
      std::vector<std::pair<int, int>> kept;  // (manifold, point) of the fragment pair's kept points
      for (size_t l = begin; l < end; ++l) {
        kept.clear();
        for (const int j : fragment_pair_manifolds_[l]) {
          const int k = order[j];
          const Manifold& m = manifolds_[k];
          const auto [a, b] = manifold_pairs_[k];
          const double same_point = 1e-9 * std::min(models_[a].shape.bounding_radius, models_[b].shape.bounding_radius);
          for (int p = 0; p < m.count; ++p) {
            const int s = slot_start_[j] + p;
            bool duplicate = false;
            for (const auto [other_k, other_p] : kept) {
              const Manifold& other = manifolds_[other_k];
              if ((other.points[other_p].point - m.points[p].point).norm() > same_point) continue;
              const double sign = fragment[manifold_pairs_[other_k].first] == fragment[a] ? 1.0 : -1.0;
              duplicate = duplicate || sign * other.normal.dot(m.normal) > 1.0 - 1e-9 || other.count > m.count;
            }
            if (duplicate) {
              slot_record_[s] = -2;
            } else if (slot_record_[s] == 0) {
              kept.emplace_back(k, p);
            }
          }
        }
      }
    });
  };
  // Builds point p of manifold order[j] into `row` (C its contact frame, mu its friction): a still
  // pair's row is the last step's, its step state reset (still_pairs.hpp); any other row is built
  // (a row is 560 bytes). Returns false where the row would carry no impulse (fill_row).
  const auto build_row = [&](size_t j, int p, const Mat3& C, double mu, ContactRow& row) {
    const int k = order[j];
    const Manifold& m = manifolds_[k];
    const int previous = still_pairs_.row(k, p);
    if (previous >= 0 && still_pairs_.previous_row(previous).mu == mu) {
      row = still_pairs_.previous_row(previous);
      row.r.setZero();
      row.status = ContactStatus::open;
      row.slip_rate = 0;
      row.q = local_velocity(row, velocities_);
      return true;
    }
    new (&row) ContactRow();
    const auto [a, b] = manifold_pairs_[k];
    if (!fill_row(row, a, b, C, m.points[p].point, m.points[p].gap, poses, inv)) return false;
    row.mu = mu;
    row.local = make_local_problem(row.local.W, row.mu);
    return true;
  };
  // Runs fn(j, m, a, b, C) for each manifold m = manifolds_[order[j]] of bodies a, b (any thread),
  // C its contact frame (normal, t1, t2 as columns); returns whether fn refused a row (returned
  // false) for any.
  const auto each_manifold = [&](const auto& fn) {
    std::atomic<bool> refused{false};
    parallel_for(nm, 32, [&](size_t begin, size_t end) {
      for (size_t j = begin; j < end; ++j) {
        const Manifold& m = manifolds_[order[j]];
        const auto [a, b] = manifold_pairs_[order[j]];
        Vec3 t1, t2;
        tangent_basis(m.normal, t1, t2);
        Mat3 C;
        C << m.normal, t1, t2;
        if (!fn(j, m, a, b, C)) refused = true;
      }
    });
    return refused.load();
  };
  // The slot path: builds the rows of the slots marked `which` in their slots (any thread).
  // Returns whether a row would carry no impulse (its slot becomes -1, the others 0).
  const auto build = [&](int which) {
    return each_manifold([&](size_t j, const Manifold& m, int a, int b, const Mat3& C) {
      const double mu = pair_friction(a, b);
      bool built = true;
      for (int p = 0; p < m.count; ++p) {
        const int s = slot_start_[j] + p;
        if (slot_record_[s] != which) continue;
        slot_record_[s] = build_row(j, p, C, mu, rows_[nb + s]) ? 0 : -1;
        built = built && slot_record_[s] == 0;
      }
      return built;
    });
  };
  // Records numbered in order: slot_record_ becomes each kept slot's record; the step's records,
  // warm-start entries and rows (bond points first) sized; each manifold's run of the warm-start
  // table and, for a face manifold (3 or 4 points), its group for NLGS (solve_nlgs: open loaded
  // points).
  manifold_records_.resize(nm + 1);
  int records = 0;
  const auto number = [&]() {
    manifold_records_[0] = 0;
    records = 0;
    for (size_t j = 0; j < nm; ++j) {
      for (int s = slot_start_[j]; s < slot_start_[j + 1]; ++s)
        if (slot_record_[s] == 0) slot_record_[s] = records++;
      manifold_records_[j + 1] = records;
    }
    rows_.resize(nb + records);  // a shrink: rows below nb + records stay where they are
    records_.resize(records);
    warm_next_.resize(records);
    warm_runs_.clear();
    groups_.group_of.clear();
    groups_.offsets.assign(1, 0);
    groups_.rows.clear();
    for (size_t j = 0; j < nm; ++j) {
      const int begin = manifold_records_[j], end = manifold_records_[j + 1];
      const auto [a, b] = manifold_pairs_[order[j]];
      if (end > begin) warm_runs_.push_back(WarmRun{pair_key(a, b), uint32_t(begin), uint32_t(end)});
      if (end - begin >= 3) {
        for (int r = begin; r < end; ++r) groups_.rows.push_back(int(nb) + r);
        groups_.offsets.push_back(int(groups_.rows.size()));
      }
    }
  };
  // The kept rows at their records, with their warm start (any thread: a pair's warm-start
  // entries are its own, one manifold per pair). `build_rows`: each row is built there in the same
  // pass (one pass over the rows); returns whether one was refused (the numbering is then wrong).
  manifold_warm_.resize(nm);
  const auto place = [&](bool build_rows) {
    return each_manifold([&](size_t j, const Manifold& m, int a, int b, const Mat3& C) {
      const int k = order[j];
      const double mu = build_rows ? pair_friction(a, b) : 0.0;
      const uint64_t key = pair_key(a, b);
      // The last step's entries of this pair, and which of them a point of this step takes.
      const auto first = std::lower_bound(warm_.begin(), warm_.end(), key,
                                          [](const WarmEntry& e, uint64_t x) { return e.pair < x; });
      auto last = first;
      while (last != warm_.end() && last->pair == key) ++last;
      int warm_started = 0;
      bool built = true;
      for (int p = 0; p < m.count; ++p) {
        const int s = slot_start_[j] + p;
        const int record = slot_record_[s];
        if (record == -1) still_pairs_.set_row(k, p, -1);
        if (record < 0) continue;
        const ManifoldPoint& mp = m.points[p];
        ContactRow& row = rows_[nb + record];
        if (build_rows && !build_row(j, p, C, mu, row)) {
          built = false;
          continue;
        }
        still_pairs_.set_row(k, p, int(nb) + record);
        // Warm start by feature identity from the last step's world impulse.
        const auto it = std::lower_bound(first, last, mp.feature_id,
                                         [](const WarmEntry& e, uint64_t f) { return e.feature < f; });
        const bool found = it != last && it->feature == mp.feature_id && !warm_used_[it - warm_.begin()];
        if (found) {
          row.r = C.transpose() * (warm_start_scale_ * it->impulse);
          warm_used_[it - warm_.begin()] = 1;
          ++warm_started;
        }
        records_[record] = ContactRecord{a, b, mp.point, m.normal, C.col(1), C.col(2), mp.gap, Vec3::Zero(), ContactStatus::open};
        warm_next_[record] = WarmEntry{key, mp.feature_id, Vec3::Zero(), mp.point, found};
      }
      // A point whose features changed (the clipped polygon's reduction to 4 points or its
      // feature codes can change while the bodies barely move) takes the impulse of the nearest
      // point of the pair that no point took by identity: a pair that persists keeps its load
      // instead of restarting a loaded point from zero (issue 11: the aqueduct's creep).
      for (int record = manifold_records_[j]; record < manifold_records_[j + 1]; ++record) {
        const WarmEntry& entry = warm_next_[record];
        if (entry.matched) continue;
        auto nearest = last;
        double best = INFINITY;
        for (auto e = first; e != last; ++e) {
          const double d = (e->point - entry.point).squaredNorm();
          if (!warm_used_[e - warm_.begin()] && d < best) best = d, nearest = e;
        }
        if (nearest == last) continue;
        rows_[nb + record].r = rows_[nb + record].basis * (warm_start_scale_ * nearest->impulse);
        warm_used_[nearest - warm_.begin()] = 1;
        ++warm_started;
      }
      manifold_warm_[j] = warm_started;
      return built;
    });
  };
  // Duplicates are found before the rows are built, taking every row to carry an impulse; the
  // rows are then built at their records with their warm start. Where one carries none (rare:
  // fill_row refuses it), the slot path starts again: all rows built in their slots, the
  // duplicates the refused row may have hidden built too and the test made again on what is known
  // then (the same rows as a test after building all), the kept rows moved down to their records
  // (serial, in order: a row moves at most to a place already passed), then their warm start.
  if (!bonds_.empty()) mark_duplicates();
  number();
  if (place(true)) {
    warm_used_.assign(warm_.size(), 0);  // the bonds' rows take no entry of it
    for (size_t j = 0; j < nm; ++j)
      for (int p = 0; p < manifolds_[order[j]].count; ++p) still_pairs_.set_row(order[j], p, -2);
    rows_.resize(nb + size_t(slot_start_[nm]));
    mark_rows();
    if (bonds_.empty()) {
      build(0);
    } else {
      mark_duplicates();
      if (build(0)) {
        build(-2);
        mark_duplicates();
      }
    }
    number();
    for (int s = 0; s < slot_start_[nm]; ++s)
      if (slot_record_[s] >= 0 && slot_record_[s] != s) rows_[nb + slot_record_[s]] = rows_[nb + s];
    place(false);
  }
  for (size_t j = 0; j < nm; ++j) stats_.warm_started += manifold_warm_[j];
}

int World::add_bond(int body_a, int body_b, double cohesion_n, double cohesion_t, std::optional<double> stiffness_n,
                    std::optional<double> stiffness_t) {
  check(body_a);
  check(body_b);
  const std::string what = "add_bond(" + std::to_string(body_a) + ", " + std::to_string(body_b) + ")";
  if (body_a == body_b) throw InputError(what + ": a bond needs two different bodies");
  if (!(cohesion_n > 0) || !std::isfinite(cohesion_n))
    throw InputError(what + ": cohesion_n must be finite and > 0, got " + std::to_string(cohesion_n));
  if (cohesion_t < 0) cohesion_t = cohesion_n;
  if (!(cohesion_t > 0) || !std::isfinite(cohesion_t))
    throw InputError(what + ": cohesion_t must be finite and > 0, got " + std::to_string(cohesion_t));
  if (stiffness_t && !stiffness_n)
    throw InputError(what + ": stiffness_t given without stiffness_n (an elastic bond needs stiffness_n)");
  if (stiffness_n && !stiffness_t) stiffness_t = *stiffness_n / 2.5;
  for (const auto& [name, k] : {std::pair{"stiffness_n", stiffness_n}, std::pair{"stiffness_t", stiffness_t}})
    if (k && (!(*k > 0) || !std::isfinite(*k)))
      throw InputError(what + ": " + name + " must be finite and > 0 (N/m^3), got " + std::to_string(*k));
  const auto pose_of = [&](int i) {
    Pose p;
    p.x = states_[i].position;
    p.R = states_[i].orientation.toRotationMatrix();
    return p;
  };
  const Pose pa = pose_of(body_a), pb = pose_of(body_b);
  const double tolerance = 1e-8 * std::min(models_[body_a].shape.bounding_radius, models_[body_b].shape.bounding_radius);
  std::vector<Vec3> polygon;
  Vec3 normal;
  double area = 0;
  if (!shared_face(models_[body_a].shape, pa, models_[body_b].shape, pb, tolerance, polygon, normal, area))
    throw InputError(what + ": the bodies share no face");
  Bond bond;
  bond.a = body_a;
  bond.b = body_b;
  bond.normal_a = pa.R.transpose() * normal;
  bond.cohesion_n = cohesion_n;
  bond.cohesion_t = cohesion_t;
  bond.area = area;
  bond.stiffness_n = stiffness_n.value_or(0.0);
  bond.stiffness_t = stiffness_t.value_or(0.0);
  // Cohesion is shared by area: each of the k points carries S = A / k.
  for (const Vec3& x : polygon) {
    BondPoint bp;
    bp.local_a = pa.R.transpose() * (x - pa.x);
    bp.local_b = pb.R.transpose() * (x - pb.x);
    bp.area = area / double(polygon.size());
    bond.points.push_back(bp);
  }
  bonds_.push_back(bond);
  fragments_dirty_ = true;
  return int(bonds_.size()) - 1;
}

void World::set_warm_start_scale(double scale) {
  if (!(scale > 0) || !std::isfinite(scale))
    throw InputError("warm_start_scale must be finite and > 0, got " + std::to_string(scale));
  warm_start_scale_ = scale;
}

void World::break_bond(int k) {
  if (k < 0 || k >= int(bonds_.size()))
    throw InputError("unknown bond index " + std::to_string(k) + " (the world has " + std::to_string(bonds_.size()) + " bonds)");
  for (BondPoint& p : bonds_[k].points) p.intact = false;
  fragments_dirty_ = true;
}

const std::vector<int>& World::fragments() {
  if (fragments_dirty_ || int(fragment_.size()) != num_bodies()) {
    fragment_ = fragment_labels(num_bodies(), bonds_);
    fragments_dirty_ = false;
  }
  return fragment_;
}

// With a row-order seed: permutes rows_ (Fisher-Yates on a splitmix64 stream of (seed, step), the
// same on every platform) and returns the order (row i of the shuffled problem is old row
// order[i]); without one, leaves rows_ as assembled and returns an empty order.
std::vector<int> World::shuffle_rows() {
  std::vector<int> order;
  if (row_order_seed_ < 0 || rows_.size() < 2) return order;
  uint64_t state = uint64_t(row_order_seed_) * 0x9E3779B97F4A7C15ull + uint64_t(step_count_);
  const auto next = [&state]() {
    uint64_t z = (state += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  };
  order.resize(rows_.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = int(i);
  for (size_t i = order.size() - 1; i > 0; --i) std::swap(order[i], order[next() % (i + 1)]);
  permute_rows(order);
  return order;
}

// Coloured sweep: sorts rows_ by colour (row_colouring.hpp) and returns the order, as shuffle_rows.
std::vector<int> World::colour_order() {
  if (row_order_seed_ >= 0) throw InputError("World: coloured_sweep and row_order_seed exclude each other");
  if (settings_.solver.method != SolverMethod::nlgs || settings_.rigid_fragments)
    throw InputError("World: coloured_sweep needs the NLGS solver on the coupled step (not hybrid, not rigid_fragments)");
  colour_rows(rows_, num_bodies(), colours_);
  permute_rows(colours_.order);
  return colours_.order;
}

// rows_[i] becomes the old rows_[order[i]].
void World::permute_rows(const std::vector<int>& order) {
  shuffled_.resize(rows_.size());
  parallel_for(order.size(), 512, [&](size_t begin, size_t end) {
    for (size_t i = begin; i < end; ++i) shuffled_[i] = rows_[order[i]];
  });
  rows_.swap(shuffled_);
}

// Puts the solved rows back in assembly order (bond rows first, then contacts), as the output expects.
void World::unshuffle_rows(const std::vector<int>& order) {
  if (order.empty()) return;
  shuffled_.resize(rows_.size());
  parallel_for(order.size(), 512, [&](size_t begin, size_t end) {
    for (size_t i = begin; i < end; ++i) shuffled_[order[i]] = rows_[i];
  });
  rows_.swap(shuffled_);
}

const StepStats& World::step() {
  if (!materials_checked_) check_pair_materials();
  const double h = settings_.dt, theta = settings_.theta;
  const int n = num_bodies();
  const bool has_gravity = settings_.gravity.squaredNorm() > 0;

  // Free velocities (explicit external forces and gyroscopic term) and the configuration q_m.
  velocities_.resize(n);
  std::vector<Pose> poses(n);
  std::vector<InverseMass> inv(n);
  parallel_for(n, 128, [&](size_t begin, size_t end) {
    for (size_t i = begin; i < end; ++i) {
      const BodyModel& m = models_[i];
      const BodyState& s = states_[i];
      const BodyDrive& d = drives_[i];
      Vec3 v = Vec3::Zero(), w = Vec3::Zero();
      if (!m.fixed) {
        v = s.velocity;
        w = s.angular_velocity;
        if (has_gravity) v += h * settings_.gravity;
        if (d.force.squaredNorm() > 0) v += (h / m.mass) * d.force;
        if (w.squaredNorm() > 0 || d.torque.squaredNorm() > 0) {
          const Mat3 R = s.orientation.toRotationMatrix();
          const Mat3 I = R * m.inertia.asDiagonal() * R.transpose();
          const Mat3 Iinv = R * m.inertia.cwiseInverse().asDiagonal() * R.transpose();
          w += h * (Iinv * (d.torque - w.cross(I * w)));
        }
        for (int k = 0; k < 3; ++k) {
          if (d.imposed[k]) v[k] = d.imposed_value[k];
          if (d.imposed[3 + k]) w[k] = d.imposed_value[3 + k];
        }
      }
      velocities_[i] << v, w;
      poses[i].x = s.position + (1 - theta) * h * s.velocity;
      poses[i].R = rotate(s.orientation, (1 - theta) * h * s.angular_velocity).toRotationMatrix();
      inv[i] = inverse_mass(m, d, poses[i].R);
    }
  });

  // Detection and the step's problem at q_m.
  const auto t_detect = Clock::now();
  still_pairs_.begin(poses, inv, alert(), reuse_still_pairs_ && !settings_.rigid_fragments);
  detect(poses, alert());
  stats_.detection_seconds = seconds_since(t_detect);
  const auto t_assemble = Clock::now();
  assemble(poses, inv);
  stats_.assembly_seconds = seconds_since(t_assemble);

  // NLGS.
  const auto t_solve = Clock::now();
  const std::vector<int> order = coloured_sweep_ ? colour_order() : shuffle_rows();
  // Face-manifold groups (velocity criterion only, docs/design.md), in the solved order: row i of
  // the solved rows is assembled row order[i].
  const bool velocity_criterion = settings_.solver.criterion == StopCriterion::velocity;
  if (velocity_criterion) {
    groups_.group_of.assign(rows_.size(), -1);
    groups_.points.resize(rows_.size());
    std::vector<int> solved_index;
    if (!order.empty()) {
      solved_index.resize(order.size());
      for (size_t i = 0; i < order.size(); ++i) solved_index[order[i]] = int(i);
    }
    const size_t nb = bond_rows_.size();
    for (size_t g = 0; g + 1 < groups_.offsets.size(); ++g)
      for (int i = groups_.offsets[g]; i < groups_.offsets[g + 1]; ++i) {
        const int assembled = groups_.rows[i];
        const int solved = order.empty() ? assembled : solved_index[assembled];
        groups_.rows[i] = solved;
        groups_.group_of[solved] = int(g);
        groups_.points[solved] = records_[assembled - nb].point;
      }
  }
  NlgsSettings solver = settings_.solver;
  solver.velocity_scale = velocity_scale();
  NlgsResult res;
  const SweepColours sweep_colours{&colours_.offsets, pool_.get()};
  if (settings_.rigid_fragments) {
    const int clusters = rigid_clusters(fragments(), models_, drives_, bonds_, cluster_of_);
    res = solve_rigid_fragments(rows_, velocities_, inv, models_, poses, cluster_of_, clusters, solver,
                                velocity_criterion ? &groups_ : nullptr, stats_.rigid);
  } else {
    res = settings_.solver.method == SolverMethod::hybrid
              ? solve_rows_hybrid(rows_, velocities_, inv, solver)
              : solve_nlgs(rows_, velocities_, inv, solver, velocity_criterion ? &groups_ : nullptr, &polish_,
                           coloured_sweep_ ? &sweep_colours : nullptr);
  }
  unshuffle_rows(order);
  if (!order.empty() && res.worst_row >= 0) res.worst_row = order[res.worst_row];
  stats_.velocity_scale = solver.velocity_scale;
  stats_.worst_contact = res.worst_row >= int(bond_rows_.size()) ? res.worst_row - int(bond_rows_.size()) : -1;
  stats_.solver_seconds = seconds_since(t_solve);
  stats_.iterations = res.iterations;
  stats_.polishes = res.polishes;
  stats_.factorizations = res.factorizations;
  stats_.error = res.error;
  stats_.converged = res.converged;
  stats_.contacts = int(rows_.size());
  if (!std::isfinite(res.error))
    throw NumericalError("step " + std::to_string(step_count_ + 1) + ": NaN in the solver (error is not finite)");
  for (int i = 0; i < n; ++i)
    if (!velocities_[i].allFinite())
      throw NumericalError("step " + std::to_string(step_count_ + 1) + ": NaN in the velocity of body " + std::to_string(i));

  // Outputs: impulses, reactions, warm-start table.
  std::fill(reactions_.begin(), reactions_.end(), Vec3::Zero());
  const size_t nb = bond_rows_.size();
  stats_.bond_points = int(nb);
  stats_.broken_points = 0;
  // Motion rule only: what counts as motion at a bond point, ten times the solver's velocity
  // resolution. The error bounds each point's velocity residual by tolerance x scale (MODEL.md §6;
  // Siconos' criterion: sqrt(sum |e|^2), scale = max(|q|, |r|, |u|)), so a point that holds may
  // keep that much.
  const bool needs_motion = settings_.breaking == BreakingRule::motion;
  const double eta = 10.0 * settings_.solver.tolerance * res.scale;
  // Least-norm bond impulses (BondImpulses::least_norm) at the intact rigid points that do not
  // move (|u| <= eta): the rule below then reads a function of the state, not of NLGS's path.
  // A point within the solver's tolerance x its tension capacity of its cone's surface is on it
  // (b, the balance the impulses must meet, is known to about that relative precision).
  stats_.least_norm_points = 0;
  stats_.least_norm_solved = true;
  if (settings_.bond_impulses == BondImpulses::least_norm && nb > 0) {
    least_norm_set_.clear();
    for (size_t k = 0; k < rows_.size(); ++k) {
      const ContactRow& row = rows_[k];
      if (row.compliance_n == 0 && row.compliance_t == 0 && local_velocity(row, velocities_).norm() <= eta)
        least_norm_set_.push_back(int(k));
    }
    if (!least_norm_set_.empty()) {
      const PolishResult ln = bond_least_norm_.least_norm(rows_, least_norm_set_, velocities_, inv,
                                                          0.1 * eta, settings_.solver.tolerance);
      stats_.least_norm_solved = ln.applied;
      stats_.least_norm_points = ln.applied ? ln.rows : 0;
    }
  }
  // Each point's world impulse and, for a bond point, its breaking (any thread), then the
  // reactions summed in row order.
  bond_broke_.resize(nb);
  row_impulses_.resize(rows_.size());
  parallel_for(nb, 256, [&](size_t begin, size_t end) {
    for (size_t k = begin; k < end; ++k) {
      const ContactRow& row = rows_[k];
      BondPoint& bp = bonds_[bond_rows_[k].first].points[bond_rows_[k].second];
      bp.impulse = world_impulse(row, row.r);
      bp.status = row.status;
      row_impulses_[k] = {row.a, row.b, bp.impulse};
      bond_broke_[k] = 0;
      // Breaking, from the converged step and irreversible: an intact point whose status is not
      // stick (open: at the tension limit; slide: on the cone). The motion rule also asks that the
      // bodies actually separate or slip there (a point at its limit while the others still hold
      // the bodies has u = 0 and keeps its bond).
      if (bp.intact && row.status != ContactStatus::stick) {
        if (needs_motion) {
          const Vec3 u = local_velocity(row, velocities_);
          const double moving = row.status == ContactStatus::open ? u[0] : std::hypot(u[1], u[2]);
          if (!(moving > eta)) continue;
        }
        bp.intact = false;
        bond_broke_[k] = 1;
      }
    }
  });
  parallel_for(records_.size(), 256, [&](size_t begin, size_t end) {
    for (size_t k = begin; k < end; ++k) {
      ContactRecord& rec = records_[k];
      const ContactRow& row = rows_[nb + k];
      rec.impulse = row.r;
      rec.status = row.status;
      warm_next_[k].impulse = world_impulse(row, row.r);
      row_impulses_[nb + k] = {row.a, row.b, warm_next_[k].impulse};
    }
  });
  for (size_t k = 0; k < nb; ++k) stats_.broken_points += bond_broke_[k];
  if (stats_.broken_points > 0) fragments_dirty_ = true;
  for (const RowImpulse& p : row_impulses_) {
    reactions_[p.b] += p.impulse / h;
    reactions_[p.a] -= p.impulse / h;
  }
  // The next step's table, sorted by (pair, feature). Each manifold's entries are one run of one
  // pair (a pair has one manifold) with distinct feature ids, so sorting the runs by pair and each
  // run (at most 4 entries) by feature gives the order of sorting the whole table by (pair,
  // feature), for a fraction of its cost (docs/design.md, Cost of a step).
  std::sort(warm_runs_.begin(), warm_runs_.end(), [](const WarmRun& x, const WarmRun& y) { return x.pair < y.pair; });
  warm_.clear();
  for (const WarmRun& run : warm_runs_) {
    const size_t first = warm_.size();
    warm_.insert(warm_.end(), warm_next_.begin() + run.begin, warm_next_.begin() + run.end);
    for (size_t i = first + 1; i < warm_.size(); ++i)
      for (size_t j = i; j > first && warm_[j].feature < warm_[j - 1].feature; --j) std::swap(warm_[j], warm_[j - 1]);
  }

  // Position update: q_{i+1} = q_i + h [(1 - theta) v_i + theta v_{i+1}] (rigid clusters: as one body).
  if (settings_.rigid_fragments) states_before_ = states_;
  parallel_for(n, 128, [&](size_t begin, size_t end) {
    for (size_t i = begin; i < end; ++i) {
      if (models_[i].fixed) continue;
      BodyState& s = states_[i];
      const Vec3 v1 = velocities_[i].head<3>(), w1 = velocities_[i].tail<3>();
      s.position += h * ((1 - theta) * s.velocity + theta * v1);
      s.orientation = rotate(s.orientation, h * ((1 - theta) * s.angular_velocity + theta * w1));
      s.velocity = v1;
      s.angular_velocity = w1;
    }
  });
  if (settings_.rigid_fragments) rigid_cluster_positions(cluster_of_, stats_.rigid.clusters, models_, states_before_, states_);
  inverse_masses_.swap(inv);
  time_ += h;
  ++step_count_;
  return stats_;
}

World::WarmStartTable World::warm_start() const {
  WarmStartTable t;
  for (const WarmEntry& e : warm_) {
    t.pair.push_back(e.pair);
    t.feature.push_back(e.feature);
    t.impulse.push_back(e.impulse);
    t.point.push_back(e.point);
  }
  return t;
}

void World::restore_warm_start(const WarmStartTable& t) {
  if (t.feature.size() != t.pair.size() || t.impulse.size() != t.pair.size() || t.point.size() != t.pair.size())
    throw InputError("restore_warm_start: pair, feature, impulse and point differ in length");
  std::vector<WarmEntry> warm(t.pair.size());
  for (size_t k = 0; k < warm.size(); ++k) {
    require_finite(t.impulse[k], "restore_warm_start: impulse " + std::to_string(k));
    require_finite(t.point[k], "restore_warm_start: point " + std::to_string(k));
    warm[k] = WarmEntry{t.pair[k], t.feature[k], t.impulse[k], t.point[k], false};
    if (k > 0 && (warm[k].pair < warm[k - 1].pair || (warm[k].pair == warm[k - 1].pair && warm[k].feature < warm[k - 1].feature)))
      throw InputError("restore_warm_start: entries are not sorted by (pair, feature) at " + std::to_string(k));
  }
  warm_.swap(warm);
}

void World::restore_body(int i, const BodyState& state, const BodyDrive& drive) {
  check(i);
  const std::string what = "restore_body: body " + std::to_string(i);
  require_finite(state.position, what + ": position");
  require_finite(state.velocity, what + ": velocity");
  require_finite(state.angular_velocity, what + ": angular_velocity");
  require_finite(drive.force, what + ": force");
  require_finite(drive.torque, what + ": torque");
  if (!state.orientation.coeffs().allFinite() || std::abs(state.orientation.norm() - 1) > 1e-9)
    throw InputError(what + ": orientation must be a finite unit quaternion");
  if (!drive.imposed_value.allFinite()) throw InputError(what + ": imposed values must be finite");
  states_[i] = state;
  drives_[i] = drive;
}

void World::set_bond_cohesion(int k, double cohesion_n, double cohesion_t) {
  if (k < 0 || k >= int(bonds_.size()))
    throw InputError("unknown bond index " + std::to_string(k) + " (the world has " + std::to_string(bonds_.size()) + " bonds)");
  const std::string what = "set_bond_cohesion(" + std::to_string(k) + ")";
  if (!(cohesion_n > 0) || !std::isfinite(cohesion_n))
    throw InputError(what + ": cohesion_n must be finite and > 0, got " + std::to_string(cohesion_n));
  if (cohesion_t < 0) cohesion_t = cohesion_n;
  if (!(cohesion_t > 0) || !std::isfinite(cohesion_t))
    throw InputError(what + ": cohesion_t must be finite and > 0, got " + std::to_string(cohesion_t));
  bonds_[k].cohesion_n = cohesion_n;
  bonds_[k].cohesion_t = cohesion_t;
}

void World::restore_bond_point(int k, int p, bool intact, const Vec3& impulse, ContactStatus status) {
  if (k < 0 || k >= int(bonds_.size()))
    throw InputError("unknown bond index " + std::to_string(k) + " (the world has " + std::to_string(bonds_.size()) + " bonds)");
  if (p < 0 || p >= int(bonds_[k].points.size()))
    throw InputError("restore_bond_point: bond " + std::to_string(k) + " has no point " + std::to_string(p));
  require_finite(impulse, "restore_bond_point: bond " + std::to_string(k) + ": impulse");
  BondPoint& bp = bonds_[k].points[p];
  bp.intact = intact;
  bp.impulse = impulse;
  bp.status = status;
  fragments_dirty_ = true;
}

void World::restore_clock(double time, long step_count) {
  if (!std::isfinite(time) || step_count < 0) throw InputError("restore_clock: time must be finite and step_count >= 0");
  time_ = time;
  step_count_ = step_count;
}

}  // namespace grainbreak

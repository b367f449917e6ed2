// Rigid-fragment step: clusters as rigid bodies in the global problem, then per-cluster bond impulses.
#include "grainbreak/rigid_fragments.hpp"

#include <algorithm>
#include <cmath>

#include <Eigen/Cholesky>
#include <Eigen/Dense>

#include "grainbreak/row_problem.hpp"

namespace grainbreak {

namespace {

Mat3 skew(const Vec3& d) {
  Mat3 S;
  S << 0, -d.z(), d.y(), d.z(), 0, -d.x(), -d.y(), d.x(), 0;
  return S;
}

// A cluster's rigid-body data at q_m.
struct ClusterBody {
  double mass = 0;
  Vec3 com = Vec3::Zero();
  Mat3 inertia = Mat3::Zero();  // world, about the centre of mass
  double radius = 0;            // max over members of |x_i - com| + bounding radius
};

// The 6 x 3 block of row `row`'s local impulse on body a (side 0) or b (side 1): the world
// linear impulse and the angular impulse about that body's centre of mass.
Eigen::Matrix<double, 6, 3> side_block(const ContactRow& row, bool b_side) {
  Eigen::Matrix<double, 6, 3> J;
  J.topRows<3>() = row.basis.transpose();
  J.bottomRows<3>() = (b_side ? row.arm_b : row.arm_a).transpose();
  if (!b_side) J = -J;
  return J;
}

// Is the local impulse r of an intact bond point inside its Mohr-Coulomb set, strictly in the
// sense of the local solver's stick test (shifted r~_n > 0, |r_t| <= mu r~_n)?
bool admissible(const ContactRow& row, const Vec3& r) {
  const double rn = r[0] + row.shift;
  return rn > 0 && r[1] * r[1] + r[2] * r[2] <= (row.mu * rn) * (row.mu * rn);
}

}  // namespace

int rigid_clusters(const std::vector<int>& fragment, const std::vector<BodyModel>& models,
                   const std::vector<BodyDrive>& drives, const std::vector<Bond>& bonds, std::vector<int>& cluster_of) {
  const int n = int(fragment.size());
  int labels = 0;
  for (int f : fragment) labels = std::max(labels, f + 1);
  std::vector<int> size(labels, 0), free(labels, 0);
  std::vector<char> excluded(labels, 0);
  for (int i = 0; i < n; ++i) {
    ++size[fragment[i]];
    if (!models[i].fixed) ++free[fragment[i]];
    if (!models[i].fixed && drives[i].any_imposed()) excluded[fragment[i]] = 1;
  }
  // An elastic bond deforms: its fragment is not rigid.
  for (const Bond& bond : bonds)
    if (bond.elastic() && bond.active()) excluded[fragment[bond.a]] = 1;
  std::vector<int> id(labels, -1);
  int clusters = 0;
  cluster_of.assign(n, -1);
  for (int i = 0; i < n; ++i) {
    const int f = fragment[i];
    if (size[f] < 2 || free[f] == 0 || excluded[f]) continue;
    if (id[f] < 0) id[f] = clusters++;
    cluster_of[i] = id[f];
  }
  return clusters;
}

NlgsResult solve_rigid_fragments(std::vector<ContactRow>& rows, std::vector<Vec6>& velocities,
                                 const std::vector<InverseMass>& inv, const std::vector<BodyModel>& models,
                                 const std::vector<Pose>& poses, const std::vector<int>& cluster_of, int nc,
                                 const NlgsSettings& settings, const RowGroups* groups, RigidFragmentStats& stats) {
  const int n = int(velocities.size());
  stats = RigidFragmentStats{};
  stats.clusters = nc;

  // Members of each cluster (CSR, body order).
  std::vector<int> member_offsets(nc + 1, 0), members;
  for (int i = 0; i < n; ++i)
    if (cluster_of[i] >= 0) ++member_offsets[cluster_of[i] + 1];
  for (int c = 0; c < nc; ++c) member_offsets[c + 1] += member_offsets[c];
  members.resize(member_offsets[nc]);
  {
    std::vector<int> fill(member_offsets.begin(), member_offsets.end() - 1);
    for (int i = 0; i < n; ++i)
      if (cluster_of[i] >= 0) members[fill[cluster_of[i]]++] = i;
  }

  // Mass, centre of mass, world inertia at q_m (parallel axes), free momentum: the cluster's free
  // velocity keeps its bodies' free linear and angular momentum. A cluster anchored to a fixed
  // body (bonded to it) stays at rest: an immovable body of the global problem.
  std::vector<ClusterBody> body(nc);
  std::vector<char> anchored(nc, 0);
  const auto world_inertia = [&](int i) -> Mat3 {
    return poses[i].R * models[i].inertia.asDiagonal() * poses[i].R.transpose();
  };
  // Global bodies: 0..n-1 the World's (members unused), n + c cluster c.
  std::vector<Vec6> vg(n + nc, Vec6::Zero());
  std::vector<InverseMass> invg(n + nc);
  for (int i = 0; i < n; ++i)
    if (cluster_of[i] < 0) vg[i] = velocities[i], invg[i] = inv[i];
  for (int c = 0; c < nc; ++c) {
    ClusterBody& B = body[c];
    for (int k = member_offsets[c]; k < member_offsets[c + 1]; ++k) {
      const int i = members[k];
      anchored[c] = anchored[c] || models[i].fixed;
      B.mass += models[i].mass;
      B.com += models[i].mass * poses[i].x;
    }
    if (anchored[c]) {
      B.com = poses[members[member_offsets[c]]].x;
      for (int k = member_offsets[c]; k < member_offsets[c + 1]; ++k)
        B.radius = std::max(B.radius, (poses[members[k]].x - B.com).norm() + models[members[k]].shape.bounding_radius);
      continue;
    }
    B.com /= B.mass;
    Vec3 P = Vec3::Zero(), L = Vec3::Zero();
    for (int k = member_offsets[c]; k < member_offsets[c + 1]; ++k) {
      const int i = members[k];
      const double m = models[i].mass;
      const Vec3 d = poses[i].x - B.com;
      const Mat3 I = world_inertia(i);
      B.inertia += I + m * (d.squaredNorm() * Mat3::Identity() - d * d.transpose());
      B.radius = std::max(B.radius, d.norm() + models[i].shape.bounding_radius);
      P += m * velocities[i].head<3>();
      L += I * velocities[i].tail<3>() + m * d.cross(velocities[i].head<3>());
    }
    const Mat3 Iinv = B.inertia.inverse();
    vg[n + c] << P / B.mass, Iinv * L;
    invg[n + c].linear = Vec3::Constant(1.0 / B.mass);
    invg[n + c].angular = Iinv;
  }

  // Split the rows. Internal to cluster c: both bodies in c (its bond points: detection never
  // pairs bodies of one fragment), or, c anchored, a contact of c with another immovable body
  // (it carries nothing while c holds). Every other row is global, remapped to cluster bodies with
  // lever arms from the cluster's centre of mass: r' = r + (x_i - X) gives arm' = arm - basis [d]x.
  const auto immovable = [&](int i) {
    return cluster_of[i] >= 0 ? bool(anchored[cluster_of[i]]) : !inv[i].responds();
  };
  std::vector<int> owner(rows.size(), -1);
  std::vector<int> internal_offsets(nc + 1, 0), internal;
  std::vector<int> global_of(rows.size(), -1), global_rows;
  std::vector<ContactRow> grows;
  for (size_t k = 0; k < rows.size(); ++k) {
    const int ca = cluster_of[rows[k].a], cb = cluster_of[rows[k].b];
    if (ca >= 0 && ca == cb) {
      owner[k] = ca;
    } else if (immovable(rows[k].a) && immovable(rows[k].b)) {
      owner[k] = ca >= 0 ? ca : cb;
    }
    if (owner[k] >= 0) {
      ++internal_offsets[owner[k] + 1];
      continue;
    }
    ContactRow g = rows[k];
    for (const bool b_side : {false, true}) {
      const int c = b_side ? cb : ca;
      if (c < 0) continue;
      int& index = b_side ? g.b : g.a;
      Mat3& arm = b_side ? g.arm_b : g.arm_a;
      arm -= g.basis * skew(poses[index].x - body[c].com);
      index = n + c;
      (b_side ? g.b_moves : g.a_moves) = !anchored[c];
      (b_side ? g.b_responds : g.a_responds) = !anchored[c];
    }
    if (ca >= 0 || cb >= 0) {
      Mat3 W = delassus_block(g, invg);
      W.diagonal() += Vec3(g.compliance_n, g.compliance_t, g.compliance_t);
      g.local = make_local_problem(W, g.mu);
      g.q = local_velocity(g, vg);
    }
    global_of[k] = int(grows.size());
    global_rows.push_back(int(k));
    grows.push_back(g);
  }
  for (int c = 0; c < nc; ++c) internal_offsets[c + 1] += internal_offsets[c];
  internal.resize(internal_offsets[nc]);
  {
    std::vector<int> fill(internal_offsets.begin(), internal_offsets.end() - 1);
    for (size_t k = 0; k < rows.size(); ++k)
      if (owner[k] >= 0) internal[fill[owner[k]]++] = int(k);
  }
  stats.global_rows = int(grows.size());
  // The global rows that touch each cluster (a fallback re-solves them with the cluster's rows).
  std::vector<int> touch_offsets(nc + 1, 0), touching;
  for (const int k : global_rows) {
    const int ca = cluster_of[rows[k].a], cb = cluster_of[rows[k].b];
    if (ca >= 0) ++touch_offsets[ca + 1];
    if (cb >= 0 && cb != ca) ++touch_offsets[cb + 1];
  }
  for (int c = 0; c < nc; ++c) touch_offsets[c + 1] += touch_offsets[c];
  touching.resize(touch_offsets[nc]);
  {
    std::vector<int> fill(touch_offsets.begin(), touch_offsets.end() - 1);
    for (const int k : global_rows) {
      const int ca = cluster_of[rows[k].a], cb = cluster_of[rows[k].b];
      if (ca >= 0) touching[fill[ca]++] = k;
      if (cb >= 0 && cb != ca) touching[fill[cb]++] = k;
    }
  }

  // The global problem: a rigid-grain packing. Face-manifold groups (velocity criterion): those of
  // global rows, renumbered.
  RowGroups global_groups;
  if (groups) {
    global_groups.group_of.assign(grows.size(), -1);
    global_groups.points.resize(grows.size());
    for (size_t g = 0; g + 1 < groups->offsets.size(); ++g) {
      bool all_global = true;
      for (int i = groups->offsets[g]; i < groups->offsets[g + 1]; ++i) all_global = all_global && global_of[groups->rows[i]] >= 0;
      if (!all_global) continue;
      for (int i = groups->offsets[g]; i < groups->offsets[g + 1]; ++i) {
        const int j = global_of[groups->rows[i]];
        global_groups.rows.push_back(j);
        global_groups.group_of[j] = int(global_groups.offsets.size()) - 1;
        global_groups.points[j] = groups->points[groups->rows[i]];
      }
      global_groups.offsets.push_back(int(global_groups.rows.size()));
    }
  }
  NlgsResult result;
  if (!grows.empty())
    result = settings.method == SolverMethod::hybrid ? solve_rows_hybrid(grows, vg, invg, settings)
                                                     : solve_nlgs(grows, vg, invg, settings, groups ? &global_groups : nullptr);
  if (result.worst_row >= 0) result.worst_row = global_rows[result.worst_row];
  stats.global_converged = result.converged;
  stats.global_residual = result.error * result.scale;

  // Back to the rows and bodies: global impulses, each member the cluster's rigid velocity, and
  // the external impulse (linear; angular about its own centre of mass) each member received.
  std::vector<Vec6> external(n, Vec6::Zero());
  for (size_t g = 0; g < grows.size(); ++g) {
    ContactRow& row = rows[global_rows[g]];
    row.r = grows[g].r;
    row.status = grows[g].status;
    row.slip_rate = grows[g].slip_rate;
    const Vec3 P = world_impulse(row, row.r);
    if (cluster_of[row.a] >= 0) external[row.a] -= (Vec6() << P, row.arm_a.transpose() * row.r).finished();
    if (cluster_of[row.b] >= 0) external[row.b] += (Vec6() << P, row.arm_b.transpose() * row.r).finished();
  }
  const std::vector<Vec6> free_velocities = velocities;
  for (int i = 0; i < n; ++i) {
    const int c = cluster_of[i];
    if (c < 0) {
      velocities[i] = vg[i];
    } else if (anchored[c]) {
      velocities[i].setZero();
    } else {
      const Vec3 V = vg[n + c].head<3>(), W = vg[n + c].tail<3>();
      velocities[i] << V + W.cross(poses[i].x - body[c].com), W;
    }
  }

  // Each cluster's internal impulses.
  std::vector<int> local_of(n, -1);
  for (int c = 0; c < nc; ++c) {
    const int m0 = member_offsets[c], nm = member_offsets[c + 1] - m0;
    for (int k = 0; k < nm; ++k) local_of[members[m0 + k]] = k;
    // f_i = M_i (v_rigid_i - v_free_i) - external_i: what the bonds must give member i. Its
    // equations, 6 per member (eq_of), except a free cluster's first member's (f is
    // self-equilibrated: it follows from the others') and fixed members' (they take any impulse).
    std::vector<Vec6> f(nm, Vec6::Zero());
    std::vector<int> eq_of(nm, -1);
    int dim = 0;
    double f_lin = 0, f_ang = 0, momentum = 0;
    for (int k = 0; k < nm; ++k) {
      const int i = members[m0 + k];
      if (models[i].fixed) continue;
      const Vec6 dv = velocities[i] - free_velocities[i];
      // The momenta f is a difference of (its round-off), as a linear impulse.
      momentum = std::max(momentum, models[i].mass * (velocities[i].head<3>().norm() + free_velocities[i].head<3>().norm() +
                                                      body[c].radius * (velocities[i].tail<3>().norm() + free_velocities[i].tail<3>().norm())));
      f[k] << models[i].mass * dv.head<3>(), world_inertia(i) * dv.tail<3>();
      f[k] -= external[i];
      f_lin = std::max(f_lin, f[k].head<3>().lpNorm<Eigen::Infinity>());
      f_ang = std::max(f_ang, f[k].tail<3>().lpNorm<Eigen::Infinity>());
      if (k > 0 || anchored[c]) eq_of[k] = 6 * dim++;
    }
    // Fast path: r = w B^T (B w B^T)^-1 f over the intact points (w: each point's tensile capacity
    // c_n S h, so the distribution minimises sum |r|^2 / (c_n S h)).
    Eigen::MatrixXd G = Eigen::MatrixXd::Zero(6 * dim, 6 * dim);
    Eigen::VectorXd fr(6 * dim);
    for (int k = 0; k < nm; ++k)
      if (eq_of[k] >= 0) fr.segment<6>(eq_of[k]) = f[k];
    int intact = 0;
    for (int j = internal_offsets[c]; j < internal_offsets[c + 1]; ++j) {
      const ContactRow& row = rows[internal[j]];
      if (row.shift <= 0) continue;
      ++intact;
      const int ea = eq_of[local_of[row.a]], eb = eq_of[local_of[row.b]];
      const Eigen::Matrix<double, 6, 3> Ja = side_block(row, false), Jb = side_block(row, true);
      if (ea >= 0) G.block<6, 6>(ea, ea) += row.shift * Ja * Ja.transpose();
      if (eb >= 0) G.block<6, 6>(eb, eb) += row.shift * Jb * Jb.transpose();
      if (ea >= 0 && eb >= 0) {
        const Eigen::Matrix<double, 6, 6> X = row.shift * Ja * Jb.transpose();
        G.block<6, 6>(ea, eb) += X;
        G.block<6, 6>(eb, ea) += X.transpose();
      }
    }
    bool fast = intact > 0 && dim > 0;
    // A hinge (diagnostics only): the intact points cannot hold the cluster rigid (singular system
    // or a residual B r - f).
    bool hinge = !fast;
    std::vector<Vec3> r_fast;
    if (fast) {
      const Eigen::LDLT<Eigen::MatrixXd> ldlt(G);
      const Eigen::VectorXd y = ldlt.solve(fr);
      fast = ldlt.info() == Eigen::Success && y.allFinite();
      hinge = !fast;
      // The distribution, its admissibility and its residual B r - f on every free member.
      std::vector<Vec6> residual(nm);
      for (int k = 0; k < nm; ++k) residual[k] = -f[k];
      double r_max = 0;
      bool admissible_all = true;
      for (int j = internal_offsets[c]; !hinge && j < internal_offsets[c + 1]; ++j) {
        const ContactRow& row = rows[internal[j]];
        Vec3 r = Vec3::Zero();
        if (row.shift > 0) {
          const int la = local_of[row.a], lb = local_of[row.b];
          const Eigen::Matrix<double, 6, 3> Ja = side_block(row, false), Jb = side_block(row, true);
          if (eq_of[la] >= 0) r += Ja.transpose() * y.segment<6>(eq_of[la]);
          if (eq_of[lb] >= 0) r += Jb.transpose() * y.segment<6>(eq_of[lb]);
          r *= row.shift;
          residual[la] += Ja * r;
          residual[lb] += Jb * r;
          // (r_max over the points up to the first inadmissible one: the acceptance's scale as
          // before the diagnostics, so that steps stay bit-identical.)
          if (admissible_all) r_max = std::max(r_max, r.lpNorm<Eigen::Infinity>());
          admissible_all = admissible_all && admissible(row, r);
        }
        r_fast.push_back(r);
      }
      fast = fast && admissible_all;
      // A cluster whose intact points cannot hold it rigid (a hinge: a bond down to one or two
      // points) leaves a residual: not a solution.
      const double scale = std::max({r_max, f_lin, f_ang / body[c].radius, momentum});
      for (int k = 0; !hinge && k < nm; ++k)
        hinge = !(models[members[m0 + k]].fixed ||
                  (residual[k].head<3>().lpNorm<Eigen::Infinity>() <= 1e-9 * scale &&
                   residual[k].tail<3>().lpNorm<Eigen::Infinity>() <= 1e-9 * scale * body[c].radius));
      fast = fast && !hinge;
    }
    if (fast) {
      // Every intact point sticks: the cluster holds; its other internal rows carry nothing.
      ++stats.fast_path_clusters;
      for (int j = internal_offsets[c], s = 0; j < internal_offsets[c + 1]; ++j, ++s) {
        ContactRow& row = rows[internal[j]];
        row.r = r_fast[s];
        row.status = row.shift > 0 ? ContactStatus::stick : ContactStatus::open;
      }
    } else if (internal_offsets[c + 1] > internal_offsets[c]) {
      // Fallback: NLGS on the cluster's internal rows and its global rows (its contacts) together,
      // the bodies on their other side immovable at their end-of-step velocities, warm-started
      // (the last step's bond impulses, the global contact impulses); its velocities and statuses
      // are the step's. The contacts are re-solved so that their impulses stay consistent with the
      // subgrains' own motion. Tried and dropped: a first stage on the internal rows alone with
      // the global impulses fixed (kept when all its points stick). Its free velocities hold the
      // rigid grain's contact impulses over one subgrain's mass, so Siconos' relative error
      // accepted velocity residuals of tolerance x those: on the quick oedometer (tolerance 1e-3)
      // subgrains spun up to 1e3 rad/s within 30 steps and the explicit gyroscopic term then
      // diverged (NaN at step 442-651).
      ++stats.fallback_clusters;
      stats.fallback_hinges += hinge;
      {
        std::vector<int> local_body(members.begin() + m0, members.begin() + m0 + nm);
        std::vector<int> solved(internal.begin() + internal_offsets[c], internal.begin() + internal_offsets[c + 1]);
        solved.insert(solved.end(), touching.begin() + touch_offsets[c], touching.begin() + touch_offsets[c + 1]);
        std::vector<ContactRow> local_rows;
        std::vector<char> changed;
        for (const int k : solved) {
          ContactRow row = rows[k];
          bool side_changed = false;
          for (const bool b_side : {false, true}) {
            int& index = b_side ? row.b : row.a;
            if (local_of[index] < 0) {
              local_of[index] = int(local_body.size());
              local_body.push_back(index);
            }
            if (cluster_of[index] != c) {
              bool& responds = b_side ? row.b_responds : row.a_responds;
              side_changed = side_changed || responds;
              responds = false;
            }
            index = local_of[index];
          }
          local_rows.push_back(row);
          changed.push_back(side_changed);
        }
        std::vector<Vec6> v(local_body.size());
        std::vector<InverseMass> local_inv(local_body.size());
        for (size_t k = 0; k < local_body.size(); ++k) {
          const int i = local_body[k];
          if (int(k) >= nm) {
            v[k] = velocities[i];
            continue;
          }
          local_inv[k] = inv[i];
          v[k] = free_velocities[i];
        }
        for (size_t j = 0; j < local_rows.size(); ++j) {
          ContactRow& row = local_rows[j];
          if (changed[j]) {
            Mat3 W = delassus_block(row, local_inv);
            W.diagonal() += Vec3(row.compliance_n, row.compliance_t, row.compliance_t);
            row.local = make_local_problem(W, row.mu);
          }
          row.q = local_velocity(row, v);
        }
        NlgsSettings local_settings = settings;
        local_settings.method = SolverMethod::nlgs;
        const NlgsResult sub = solve_nlgs(local_rows, v, local_inv, local_settings);
        stats.fallback_sweeps += sub.iterations;
        if (!sub.converged) {
          ++stats.fallback_unconverged;
          const double residual = sub.error * sub.scale;
          if (!(residual <= stats.worst_fallback_residual)) {
            stats.worst_fallback_residual = residual;
            stats.worst_fallback_members = nm;
            stats.worst_fallback_intact = intact;
            stats.worst_fallback_hinge = hinge;
          }
        }
        result.converged = result.converged && sub.converged;
        if (!(sub.error <= result.error)) result.error = sub.error;
        for (size_t j = 0; j < solved.size(); ++j) {
          ContactRow& row = rows[solved[j]];
          row.r = local_rows[j].r;
          row.status = local_rows[j].status;
          row.slip_rate = local_rows[j].slip_rate;
        }
        for (int k = 0; k < nm; ++k) velocities[members[m0 + k]] = v[k];
        for (size_t k = 0; k < local_body.size(); ++k) local_of[local_body[k]] = -1;
        for (int k = 0; k < nm; ++k) local_of[members[m0 + k]] = k;
      }
    }
    for (int k = 0; k < nm; ++k) local_of[members[m0 + k]] = -1;
  }
  return result;
}

void rigid_cluster_positions(const std::vector<int>& cluster_of, int nc, const std::vector<BodyModel>& models,
                             const std::vector<BodyState>& before, std::vector<BodyState>& states) {
  std::vector<int> first(nc, -1);
  std::vector<char> rigid(nc, 1);
  std::vector<double> mass(nc, 0);
  std::vector<Vec3> com0(nc, Vec3::Zero()), com1(nc, Vec3::Zero());
  const int n = int(states.size());
  for (int i = 0; i < n; ++i) {
    const int c = cluster_of[i];
    if (c < 0) continue;
    if (first[c] < 0) first[c] = i;
    const int f = first[c];
    rigid[c] = rigid[c] && !models[i].fixed && before[i].angular_velocity == before[f].angular_velocity &&
               states[i].angular_velocity == states[f].angular_velocity;
    mass[c] += models[i].mass;
    com0[c] += models[i].mass * before[i].position;
    com1[c] += models[i].mass * states[i].position;
  }
  for (int i = 0; i < n; ++i) {
    const int c = cluster_of[i];
    if (c < 0 || !rigid[c] || i == first[c]) continue;
    const int f = first[c];
    // The common rotation of the step, from the first body's orientations.
    const Mat3 dR = (states[f].orientation * before[f].orientation.conjugate()).toRotationMatrix();
    states[i].position = com1[c] / mass[c] + dR * (before[i].position - com0[c] / mass[c]);
  }
  for (int c = 0; c < nc; ++c)
    if (rigid[c] && first[c] >= 0) {
      const int f = first[c];
      const Mat3 dR = (states[f].orientation * before[f].orientation.conjugate()).toRotationMatrix();
      states[f].position = com1[c] / mass[c] + dR * (before[f].position - com0[c] / mass[c]);
    }
}

}  // namespace grainbreak

// The World: bodies, contact detection and the Moreau-Jean time step (MODEL.md §2-§4, §6).
#pragma once
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "grainbreak/body.hpp"
#include "grainbreak/bond.hpp"
#include "grainbreak/broad_phase.hpp"
#include "grainbreak/narrow_phase.hpp"
#include "grainbreak/nlgs.hpp"
#include "grainbreak/stick_polish.hpp"
#include "grainbreak/still_pairs.hpp"
#include "grainbreak/rigid_fragments.hpp"
#include "grainbreak/row_colouring.hpp"
#include "grainbreak/thread_pool.hpp"

namespace grainbreak {

// When an intact bond point breaks (MODEL.md §5), decided at the end of each step:
//   status: its converged status is not stick (open at the tension limit, or sliding on the
//           Mohr-Coulomb cone): LMGC90's IQS_MOHR_DS_CLB rule, the default;
//   motion: as status, and the bodies also separate or slip there by more than the solver's
//           velocity resolution (docs/design.md, Bonds).
enum class BreakingRule : int8_t { status = 0, motion = 1 };

// Which impulses of a step's intact rigid bond points the breaking rule reads:
//   solver:     the solver's (NLGS picks one of a hyperstatic grain's many by its path; the default),
//   least_norm: among those with the step's body velocities, each point in its Mohr-Coulomb cone,
//               the least-norm ones (sum |r|^2 / (c_n S h), unique: StickPolish::least_norm;
//               docs/design.md, Bonds), at the points whose velocity is within the solver's
//               resolution (the motion rule's); the others keep the solver's.
enum class BondImpulses : int8_t { solver = 0, least_norm = 1 };

// "solver" or "least_norm"; InputError naming the parameter otherwise.
BondImpulses bond_impulses_rule(const std::string& name);
const char* bond_impulses_name(BondImpulses rule);

// "status" or "motion"; InputError naming the parameter otherwise.
BreakingRule breaking_rule(const std::string& name);
const char* breaking_rule_name(BreakingRule rule);

// Settings of a World, with their defaults.
struct WorldSettings {
  double dt = 1e-4;                      // time step h, s
  Vec3 gravity = Vec3(0, 0, -9.81);      // m/s^2
  double theta = 0.5;                    // Moreau-Jean theta in [1/2, 1]
  double friction = 0.3;                 // Coulomb coefficient of pairs without a table entry
  double alert = -1;                     // alert distance, m; < 0: 5% of the median body radius
  BreakingRule breaking = BreakingRule::status;  // when a bond point breaks (see above)
  BondImpulses bond_impulses = BondImpulses::solver;  // which impulses it reads (see above)
  // Velocity scale V of the solver's velocity criterion (MODEL.md §6), m/s; <= 0: |g| h, or
  // without gravity the largest free speed of a body in the step (|v| + |w| x bounding radius).
  double reference_speed = 0;
  // Rigid-fragment step (docs/design.md, Rigid fragments): every fragment of >= 2 bodies, none
  // fixed or driven, moves as one rigid body in the contact problem; its bond impulses come from
  // a per-fragment problem (min-norm, or NLGS on its own rows where that is not admissible).
  bool rigid_fragments = false;
  // Threads of a step's detection and assembly (docs/design.md, Threads); 0: the hardware's. Any
  // count gives the same bits as 1, the default (a study already runs one process per core).
  int threads = 1;
  NlgsSettings solver;                   // solver.velocity_scale is set by each step
};

// One contact point of the last step, for output.
struct ContactRecord {
  int body_a, body_b;
  Vec3 point, normal, t1, t2;
  double gap;
  Vec3 impulse;  // (n, t1, t2), N s
  ContactStatus status;
};

struct StepStats {
  int iterations = 0;
  double error = 0;
  bool converged = true;
  double velocity_scale = 0;    // V of the step's velocity criterion, m/s (MODEL.md §6)
  int warm_started = 0;         // contact points that found last step's impulse
  int polishes = 0;             // stick polishes kept (NlgsSettings::polish)
  int factorizations = 0;       // numeric factorisations the polishes did
  int worst_contact = -1;       // velocity criterion: index in contacts() of the point with the
                                // largest error at exit (-1: none, or a bond point)
  int contacts = 0;             // contact points in the step's problem (bond points included)
  int bond_points = 0;          // of which bond points (intact or broken, of active bonds)
  int broken_points = 0;        // bond points that broke in this step
  int least_norm_points = 0;    // bond_impulses = least_norm: points given least-norm impulses
  bool least_norm_solved = true;  // false: its Newton did not converge, the solver's impulses kept
  int pairs_tested = 0;         // pairs that reached the narrow phase
  int pairs_reused = 0;         // of which reused from the last step (still_pairs.hpp)
  double detection_seconds = 0;  // wall time of the broad and narrow phases
  double assembly_seconds = 0;   // wall time of the rows' assembly (bond points and contacts)
  double solver_seconds = 0;
  RigidFragmentStats rigid;     // rigid-fragment step only (all 0 otherwise)
};

class World {
 public:
  explicit World(const WorldSettings& settings);

  // Bodies: returns the body index. Vertices in world coordinates.
  int add_polyhedron(const std::vector<Vec3>& vertices, double density, const Vec3& velocity,
                     const Vec3& angular_velocity, bool fixed, const std::string& material);
  int material_index(const std::string& name);  // creates the material on first use
  void set_pair_friction(const std::string& material_a, const std::string& material_b, double mu);

  void impose_velocity(int body, const std::array<bool, 6>& imposed, const Vec6& value);
  void apply_force(int body, const Vec3& force, const Vec3& torque);
  // Replaces a free body's mass (kg) and principal moments of inertia (kg m^2, body frame; none:
  // the current ones scaled with the mass), e.g. a servo plate whose mass follows its load
  // (docs/design.md, Oedometer). InputError naming the body for a fixed body or a value that is
  // not finite and > 0. The shape, and so the volume, stays; the density becomes mass / volume.
  void set_mass(int body, double mass, std::optional<Vec3> inertia = std::nullopt);
  // Each setting given replaces the current one; the others stay.
  void set_solver(std::optional<double> tolerance = std::nullopt, std::optional<int> max_iterations = std::nullopt,
                  std::optional<StopCriterion> criterion = std::nullopt);
  void set_solver_method(SolverMethod method) { settings_.solver.method = method; }
  void set_solver_polish(bool polish) { settings_.solver.polish = polish; }
  // Factor on the warm-start impulses of the next step (1, the default: none). For a load that
  // ramps quasi-statically, the ratio of the next step's load to the last's: the warm start is then
  // the last solution scaled to the new load (docs/design.md, Crushing). Kept until changed.
  void set_warm_start_scale(double scale);
  double warm_start_scale() const { return warm_start_scale_; }
  // Solve each step's rows in a random order drawn from (seed, step) (a robustness check: how much
  // of a result is NLGS's path); seed < 0 restores the assembly order (the default).
  void set_row_order_seed(long long seed) { row_order_seed_ = seed; }
  // Reuse of the narrow phase and rows of pairs whose bodies have not moved bit for bit
  // (still_pairs.hpp; exact, on by default; the rigid-fragment step never reuses).
  void set_reuse_still_pairs(bool reuse) { reuse_still_pairs_ = reuse; }
  bool reuse_still_pairs() const { return reuse_still_pairs_; }
  long long row_order_seed() const { return row_order_seed_; }
  // Threads of detection and assembly (WorldSettings::threads; 0: the hardware's), kept by the
  // World in a pool; InputError for a count < 0 or > max_threads. threads(): the count in use.
  void set_threads(int threads);
  int threads() const { return pool_ ? pool_->threads() : 1; }
  // Coloured sweep (opt-in; docs/design.md, Threads): each step's rows solved colour by colour
  // (row_colouring.hpp), a colour's rows at once on the World's threads. The same bits for every
  // thread count, but another order than the assembly's, so other results than the default.
  // NLGS on the coupled step only: with the hybrid solver, the rigid-fragment step or a row-order
  // seed, step() raises InputError.
  void set_coloured_sweep(bool coloured) { coloured_sweep_ = coloured; }
  bool coloured_sweep() const { return coloured_sweep_; }
  int colours() const { return coloured_sweep_ ? int(colours_.offsets.size()) - 1 : 0; }  // in the last step

  // Bonds: bodies must share a face (found geometrically); c_t < 0 means c_t = c_n. Stiffnesses
  // per unit area (N/m^3) make the bond elastic-brittle; none: rigid (the default); k_t alone is
  // an error, k_n alone gives k_t = k_n / 2.5 (an isotropic material of Poisson ratio 0.25).
  // Returns the bond index.
  int add_bond(int body_a, int body_b, double cohesion_n, double cohesion_t,
               std::optional<double> stiffness_n = std::nullopt, std::optional<double> stiffness_t = std::nullopt);
  const std::vector<Bond>& bonds() const { return bonds_; }
  void break_bond(int bond);  // by hand: every point of the bond becomes a plain Coulomb point
  // Fragment label of every body (connected by intact bond points).
  const std::vector<int>& fragments();

  // One Moreau-Jean step; returns its statistics. Throws NumericalError on NaN.
  const StepStats& step();

  // Read access.
  int num_bodies() const { return int(models_.size()); }
  const BodyModel& model(int i) const { return models_.at(check(i)); }
  const BodyState& state(int i) const { return states_.at(check(i)); }
  const BodyDrive& drive(int i) const { return drives_.at(check(i)); }
  Vec3 reaction(int i) const { return reactions_.at(check(i)); }  // N, over the last step
  const std::vector<ContactRecord>& contacts() const { return records_; }
  // The last step's rows (bond points first) and inverse masses: its problem (row_problem.hpp).
  const std::vector<ContactRow>& rows() const { return rows_; }
  const std::vector<InverseMass>& inverse_masses() const { return inverse_masses_; }
  const StepStats& stats() const { return stats_; }
  const WorldSettings& settings() const { return settings_; }
  double time() const { return time_; }
  long step_count() const { return step_count_; }
  double alert() const;
  double pair_friction(int body_a, int body_b) const;
  const std::vector<std::string>& materials() const { return material_names_; }

 private:
  int check(int i) const;
  bool immovable(int i) const { return models_[i].fixed || drives_[i].all_imposed(); }
  double velocity_scale() const;
  void check_pair_materials();
  void detect(const std::vector<Pose>& poses, double alert);
  void assemble(const std::vector<Pose>& poses, const std::vector<InverseMass>& inv);
  void assemble_contacts(const std::vector<Pose>& poses, const std::vector<InverseMass>& inv);
  // body(begin, end) on blocks of [0, n) on the World's threads (each item writes its own slots).
  template <typename F>
  void parallel_for(size_t n, size_t block, F&& body) {
    if (!pool_ || n <= block) return body(size_t(0), n);
    pool_->parallel_for(n, block, body);
  }
  void assemble_bonds(const std::vector<Pose>& poses, const std::vector<InverseMass>& inv);
  std::vector<int> shuffle_rows();
  std::vector<int> colour_order();
  void permute_rows(const std::vector<int>& order);
  void unshuffle_rows(const std::vector<int>& order);
  bool fill_row(ContactRow& row, int a, int b, const Mat3& frame, const Vec3& point, double gap,
                const std::vector<Pose>& poses, const std::vector<InverseMass>& inv) const;

  WorldSettings settings_;
  std::vector<BodyModel> models_;
  std::vector<BodyState> states_;
  std::vector<BodyDrive> drives_;
  std::vector<std::string> material_names_;
  std::map<std::pair<int, int>, double> pair_friction_;
  std::vector<Bond> bonds_;
  std::vector<int> cluster_of_;  // rigid-fragment step: per body, its cluster or -1
  std::vector<BodyState> states_before_;  // rigid-fragment step: the states before the position update
  std::vector<int> fragment_;  // per body; recomputed when a bond breaks or is added
  bool fragments_dirty_ = true;
  bool materials_checked_ = false;  // every material of pair_friction_ has a body (checked at step)

  // Per-step work arrays, kept to avoid reallocations.
  BroadPhase broad_phase_;
  std::vector<Aabb> boxes_;
  // Each body's vertices and face normals rotated to the world at q_m (separated_by_face_plane),
  // body i's from rotated_vertices_[vertex_start_[i]] and rotated_normals_[face_start_[i]].
  std::vector<Vec3> rotated_vertices_, rotated_normals_;
  std::vector<size_t> vertex_start_, face_start_;
  std::vector<Eigen::Vector4d> spheres_;  // per body: position at q_m and bounding radius (compact)
  std::vector<int> material_of_;          // per body: its material (compact, for pair_friction)
  std::unique_ptr<ThreadPool> pool_;  // threads > 1 only
  std::vector<std::pair<int, int>> pairs_;
  std::vector<std::vector<std::pair<int, int>>> pair_blocks_;  // broad phase: each block's pairs
  std::vector<int> manifold_of_pair_;  // per pair: its manifold's index, or -1 (no point)
  std::vector<Manifold> manifolds_;
  std::vector<std::pair<int, int>> manifold_pairs_;
  std::vector<ContactRow> rows_;  // bond points first, then contact points
  RowGroups groups_;              // the face manifolds' rows (assemble, then in solved order)
  StickPolish polish_;            // the stick polish's work space (kept: its analysis is reused)
  StickPolish bond_least_norm_;   // bond_impulses = least_norm: its work space and last dual y
  std::vector<int> least_norm_set_;  // its points (rows), per step
  StillPairs still_pairs_;        // the last step's manifolds and rows, for pairs that have not moved
  bool reuse_still_pairs_ = true;
  std::vector<std::pair<int, int>> bond_rows_;  // (bond, point) of each leading bond row
  std::vector<Vec6> velocities_;
  std::vector<InverseMass> inverse_masses_;  // of the last step (at its q_m)
  std::vector<ContactRecord> records_;
  std::vector<Vec3> reactions_;
  // Friction of each pair of materials (#materials by #materials), rebuilt with the materials check.
  std::vector<double> friction_table_;
  // Scenes with bonds (assemble): each fragment pair's manifolds (positions in manifold_order_),
  // as lists reused from step to step (manifold k's: fragment_pair_manifolds_[fragment_pair_of_[k]]).
  std::vector<std::pair<uint64_t, int>> fragment_pair_keys_;
  std::vector<int> fragment_pair_of_, manifold_order_;
  std::vector<std::vector<int>> fragment_pair_manifolds_;
  size_t fragment_pairs_ = 0;  // lists in use
  // Contact assembly in three passes (assemble_contacts): each manifold's candidate rows in slots
  // (manifold order[j]'s from slot_start_[j]), which of them are kept (the duplicate test), then
  // the kept rows, records and warm starts in place.
  std::vector<int> slot_start_;       // #manifolds + 1
  std::vector<int> slot_record_;      // per slot: its record, -1 no row (fill_row refused), -2 duplicate
  std::vector<int> manifold_records_;  // #manifolds + 1: manifold order[j]'s records from [j] to [j + 1]
  std::vector<int> manifold_warm_;     // per manifold (in order): its points that found a warm start
  std::vector<int> bond_start_;        // #bonds + 1: bond k's rows from bond_start_[k] (before dropping)
  std::vector<char> bond_kept_;
  std::vector<char> bond_broke_;       // per bond row: its point broke in this step
  struct RowImpulse {
    int a, b;
    Vec3 impulse;  // world impulse on b (a gets its opposite), N s
  };
  std::vector<RowImpulse> row_impulses_;  // per row of the step, for the reactions

  // Warm start: world impulses of the last step's points, sorted by (a, b, feature id), with
  // their positions (points whose features changed take the nearest one's impulse).
  struct WarmEntry {
    uint64_t pair;
    uint64_t feature;
    Vec3 impulse;
    Vec3 point;
    bool matched;  // (while assembling) found its predecessor by feature id
  };
  std::vector<WarmEntry> warm_, warm_next_;
  // Each manifold's entries of warm_next_ (one pair, unique feature ids): [begin, end) and its pair.
  struct WarmRun {
    uint64_t pair;
    uint32_t begin, end;
  };
  std::vector<WarmRun> warm_runs_;
  std::vector<char> warm_used_;  // per entry of warm_: taken by a point of this step

  double warm_start_scale_ = 1.0;
  long long row_order_seed_ = -1;       // < 0: rows solved in assembly order
  std::vector<ContactRow> shuffled_;   // work array of shuffle_rows
  bool coloured_sweep_ = false;
  RowColours colours_;                 // the last step's (coloured sweep)
  mutable double default_alert_ = -1;  // the default alert, computed once per set of bodies
  StepStats stats_;
  double time_ = 0;
  long step_count_ = 0;

 public:
  // Checkpoints: the mutable state a step reads beyond the bodies and bonds as added (body states
  // and drives, bond cohesions and points, the warm-start table, the clock, the solver settings).
  // A restore needs a World built the same way (same bodies and bonds in the same order); after
  // it, stepping is bit-identical to the World the state was read from.
  struct WarmStartTable {
    std::vector<uint64_t> pair, feature;  // sorted by (pair, feature), as a step leaves them
    std::vector<Vec3> impulse;            // world impulses, N s
    std::vector<Vec3> point;              // world positions (the warm start's nearest-point fallback), m
  };
  WarmStartTable warm_start() const;
  void restore_warm_start(const WarmStartTable& table);
  void restore_body(int i, const BodyState& state, const BodyDrive& drive);
  // Sets a bond's strengths (Pa; c_t < 0 means c_t = c_n), e.g. after a deposition at another cohesion.
  void set_bond_cohesion(int bond, double cohesion_n, double cohesion_t);
  void restore_bond_point(int bond, int point, bool intact, const Vec3& impulse, ContactStatus status);
  void restore_clock(double time, long step_count);
};

}  // namespace grainbreak

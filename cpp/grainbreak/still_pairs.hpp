// Narrow-phase results and assembled rows reused for pairs whose bodies have not moved (issue 11 §2).
#pragma once
#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "grainbreak/body.hpp"
#include "grainbreak/narrow_phase.hpp"
#include "grainbreak/nlgs.hpp"
#include "grainbreak/types.hpp"

namespace grainbreak {

// A still structure (the stick polish's rest sets its bodies' velocities to zero, so their poses
// stay the same bit for bit) repeats the same narrow phase and the same rows every step. Where
// both bodies of a pair have the same pose (x, R) and inverse mass as at the last step, bit for
// bit, and the alert distance is the same, the last step's manifold is this step's (collide is a
// function of those), and a point's row is the last step's with its step state reset (impulse,
// status, slip rate) and q recomputed from this step's free velocities (fill_row is a function of
// the same inputs and the friction coefficient, which is compared too). Results are therefore
// bit-identical with and without it (tests/test_still_pairs.py). World's hooks: detect (find /
// add) and assemble (keep_rows / row / set_row).
class StillPairs {
 public:
  // Start of a step's detection: which bodies are unchanged since the last step; the last step's
  // entries become the previous ones. `enabled` false: nothing is reused (every find misses).
  void begin(const std::vector<Pose>& poses, const std::vector<InverseMass>& inv, double alert, bool enabled);
  // The last step's manifold of pair (a, b) where both bodies are unchanged: m set and the index
  // of its entry of the last step returned; -1 otherwise (m untouched).
  int find(int a, int b, Manifold& m) const;
  // This step's pairs, in detection order: resize to their number, then set each pair's
  // manifold (count 0: no contact; `previous`: what find returned), from any thread for distinct
  // i, then finish. Pairs with points are numbered as World::manifolds_ (0, 1, ...).
  void resize(std::size_t pairs);
  void set(std::size_t i, int a, int b, const Manifold& m, int previous);
  void finish();
  const Manifold& manifold(std::size_t i) const { return entries_[i].manifold; }
  bool has_points(std::size_t i) const { return has_points_[i]; }

  // Assembly: takes the last step's rows (swapped with `rows`, which is left with unspecified
  // contents: the caller sizes it and fills every row).
  void keep_rows(std::vector<ContactRow>& rows);
  // The last step's row of point p of manifold k (as numbered by add) where the manifold was
  // reused: >= 0 its index (see previous_row), -1 that point had no row (fill_row refused it),
  // -2 unknown (assemble it).
  int row(int k, int p) const;
  const ContactRow& previous_row(int index) const { return rows_before_[index]; }
  // This step's row index of point p of manifold k (-1: none); from any thread for distinct k.
  void set_row(int k, int p, int index);

  int reused() const { return reused_; }  // manifolds reused in this step

 private:
  struct Entry {
    uint64_t pair;
    Manifold manifold;
    bool reused;
    int previous;                 // index of the same pair's entry of the last step (-1: not reused)
    std::array<int, 4> rows;      // per point: its row index (-1 none, -2 not assembled)
  };
  std::vector<Pose> poses_;       // the last step's poses and inverse masses
  std::vector<InverseMass> inv_;
  std::vector<char> unchanged_;   // per body: same pose and inverse mass as at the last step
  double alert_ = -1;
  std::vector<Entry> entries_, previous_;
  std::vector<std::pair<uint64_t, int>> index_, previous_index_;  // (pair, entry), sorted
  std::vector<int> manifold_entry_;  // per manifold with points: its entry
  std::vector<char> has_points_, reused_flag_;  // per entry of this step (compact, for finish)
  std::vector<ContactRow> rows_before_;
  int reused_ = 0;
};

}  // namespace grainbreak

// Reuse of a still pair's narrow phase and rows (still_pairs.hpp, docs/design.md Stillness).
#include "grainbreak/still_pairs.hpp"

#include <algorithm>
#include <cstring>

namespace grainbreak {

namespace {

template <class M>
bool same_bits(const M& x, const M& y) {
  return std::memcmp(x.data(), y.data(), sizeof(double) * std::size_t(x.size())) == 0;
}

uint64_t key_of(int a, int b) { return (uint64_t(uint32_t(a)) << 32) | uint32_t(b); }

}  // namespace

void StillPairs::begin(const std::vector<Pose>& poses, const std::vector<InverseMass>& inv, double alert,
                       bool enabled) {
  const std::size_t n = poses.size();
  const bool comparable = enabled && poses_.size() == n && alert == alert_;
  unchanged_.assign(n, 0);
  if (comparable)
    for (std::size_t i = 0; i < n; ++i)
      unchanged_[i] = same_bits(poses[i].x, poses_[i].x) && same_bits(poses[i].R, poses_[i].R) &&
                      same_bits(inv[i].linear, inv_[i].linear) && same_bits(inv[i].angular, inv_[i].angular);
  poses_ = poses;
  inv_ = inv;
  alert_ = alert;
  // This step's entries are built anew; the last step's are looked up by pair.
  previous_.swap(entries_);  // entries_ keeps the old buffer: resize and set overwrite it
  std::sort(index_.begin(), index_.end());
  previous_index_.swap(index_);
  index_.clear();
  manifold_entry_.clear();
  reused_ = 0;
  if (!enabled) previous_.clear(), previous_index_.clear();
}

int StillPairs::find(int a, int b, Manifold& m) const {
  if (!unchanged_[a] || !unchanged_[b]) return -1;
  const uint64_t key = key_of(a, b);
  const auto it = std::lower_bound(previous_index_.begin(), previous_index_.end(), std::pair<uint64_t, int>(key, -1));
  if (it == previous_index_.end() || it->first != key) return -1;
  m = previous_[it->second].manifold;
  return it->second;
}

void StillPairs::resize(std::size_t pairs) {
  entries_.resize(pairs);
  index_.resize(pairs);
  has_points_.resize(pairs);
  reused_flag_.resize(pairs);
}

void StillPairs::set(std::size_t i, int a, int b, const Manifold& m, int previous) {
  Entry& e = entries_[i];
  e.pair = key_of(a, b);
  e.manifold = m;
  e.reused = previous >= 0;
  e.previous = previous;
  e.rows = {-2, -2, -2, -2};
  index_[i] = {e.pair, int(i)};
  has_points_[i] = m.count > 0;
  reused_flag_[i] = previous >= 0;
}

void StillPairs::finish() {
  manifold_entry_.clear();
  reused_ = 0;
  for (std::size_t i = 0; i < entries_.size(); ++i) {
    if (has_points_[i]) manifold_entry_.push_back(int(i));
    reused_ += reused_flag_[i];
  }
}

void StillPairs::keep_rows(std::vector<ContactRow>& rows) {
  rows_before_.swap(rows);
}

int StillPairs::row(int k, int p) const {
  const Entry& e = entries_[manifold_entry_[k]];
  return e.reused ? previous_[e.previous].rows[p] : -2;
}

void StillPairs::set_row(int k, int p, int index) { entries_[manifold_entry_[k]].rows[p] = index; }

}  // namespace grainbreak

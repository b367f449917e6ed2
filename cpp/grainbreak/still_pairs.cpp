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
  previous_.swap(entries_);
  entries_.clear();
  std::sort(index_.begin(), index_.end());
  previous_index_.swap(index_);
  index_.clear();
  manifold_entry_.clear();
  reused_ = 0;
  if (!enabled) previous_.clear(), previous_index_.clear();
}

bool StillPairs::find(int a, int b, Manifold& m) const {
  if (!unchanged_[a] || !unchanged_[b]) return false;
  const uint64_t key = key_of(a, b);
  const auto it = std::lower_bound(previous_index_.begin(), previous_index_.end(), std::pair<uint64_t, int>(key, -1));
  if (it == previous_index_.end() || it->first != key) return false;
  m = previous_[it->second].manifold;
  return true;
}

void StillPairs::add(int a, int b, const Manifold& m, bool reused) {
  Entry e{key_of(a, b), m, reused, -1, {-2, -2, -2, -2}};
  if (reused) {
    const auto it = std::lower_bound(previous_index_.begin(), previous_index_.end(), std::pair<uint64_t, int>(e.pair, -1));
    e.previous = it->second;
    ++reused_;
  }
  index_.emplace_back(e.pair, int(entries_.size()));
  if (m.count > 0) manifold_entry_.push_back(int(entries_.size()));
  entries_.push_back(e);
}

void StillPairs::keep_rows(std::vector<ContactRow>& rows) {
  rows_before_.swap(rows);
  rows.clear();
}

int StillPairs::row(int k, int p) const {
  const Entry& e = entries_[manifold_entry_[k]];
  return e.reused ? previous_[e.previous].rows[p] : -2;
}

void StillPairs::set_row(int k, int p, int index) { entries_[manifold_entry_[k]].rows[p] = index; }

}  // namespace grainbreak

// Broad phase: candidate pairs whose enlarged bounding boxes overlap, in time linear in the bodies.
#pragma once
#include <algorithm>
#include <cstdint>
#include <utility>
#include <vector>

#include "grainbreak/types.hpp"

namespace grainbreak {

struct Aabb {
  Vec3 lo, hi;
  bool overlaps(const Aabb& o) const {
    return lo.x() <= o.hi.x() && o.lo.x() <= hi.x() && lo.y() <= o.hi.y() && o.lo.y() <= hi.y() &&
           lo.z() <= o.hi.z() && o.lo.z() <= hi.z();
  }
};

// Uniform hash grid, rebuilt every step. Cell size follows the median box; boxes spanning many
// cells (walls, plates) are kept aside and tested against every box. Each overlapping pair (i < j)
// is reported once; pairs where skip(i, j) is true are never reported.
class BroadPhase {
 public:
  template <typename Skip>
  void find_pairs(const std::vector<Aabb>& boxes, Skip skip, std::vector<std::pair<int, int>>& pairs);

  // find_pairs in parts, for a caller that splits the work (World's threads): build the grid, then
  // append the pairs of the grid's boxes i in [begin, end) (with boxes j > i; const, so ranges may
  // run at once), then those of the boxes kept out of the grid. The parts for consecutive ranges,
  // concatenated, then the large ones, are find_pairs' list in its order.
  void build(const std::vector<Aabb>& boxes);
  template <typename Skip>
  void grid_pairs(const std::vector<Aabb>& boxes, Skip skip, int begin, int end,
                  std::vector<std::pair<int, int>>& pairs) const;
  template <typename Skip>
  void large_pairs(const std::vector<Aabb>& boxes, Skip skip, std::vector<std::pair<int, int>>& pairs) const;

 private:
  struct Entry {
    int body;
    int32_t cell[3];
  };
  // Calls f(cell) for every cell of the range lo..hi (inclusive).
  template <typename F>
  static void for_each_cell(const int32_t lo[3], const int32_t hi[3], F f) {
    int32_t c[3];
    for (c[0] = lo[0]; c[0] <= hi[0]; ++c[0])
      for (c[1] = lo[1]; c[1] <= hi[1]; ++c[1])
        for (c[2] = lo[2]; c[2] <= hi[2]; ++c[2]) f(c);
  }
  void cell_range(const Aabb& b, int32_t lo[3], int32_t hi[3]) const;
  uint32_t bucket(const int32_t c[3]) const {
    const uint32_t h = uint32_t(c[0]) * 73856093u ^ uint32_t(c[1]) * 19349663u ^ uint32_t(c[2]) * 83492791u;
    return h & (num_buckets_ - 1);
  }

  double inv_cell_ = 1;
  Vec3 origin_ = Vec3::Zero();
  uint32_t num_buckets_ = 1;
  std::vector<int> large_;            // bodies kept out of the grid
  std::vector<char> is_large_;
  std::vector<uint32_t> bucket_start_;  // num_buckets + 1
  std::vector<Entry> entries_;          // grouped by bucket
  std::vector<uint32_t> scratch_bucket_;  // bucket of each unsorted entry
  std::vector<Entry> unsorted_;
  std::vector<uint32_t> fill_;  // next free slot of each bucket
};

template <typename Skip>
void BroadPhase::find_pairs(const std::vector<Aabb>& boxes, Skip skip, std::vector<std::pair<int, int>>& pairs) {
  pairs.clear();
  build(boxes);
  grid_pairs(boxes, skip, 0, int(boxes.size()), pairs);
  large_pairs(boxes, skip, pairs);
}

template <typename Skip>
void BroadPhase::grid_pairs(const std::vector<Aabb>& boxes, Skip skip, int begin, int end,
                            std::vector<std::pair<int, int>>& pairs) const {
  int32_t lo[3], hi[3];
  for (int i = begin; i < end; ++i) {
    if (is_large_[i]) continue;
    cell_range(boxes[i], lo, hi);
    for_each_cell(lo, hi, [&](const int32_t c[3]) {
      const uint32_t b = bucket(c);
      // A bucket's entries are in increasing body order (counting sort, stable): start past i.
      const Entry* const first = entries_.data() + bucket_start_[b];
      const Entry* const last = entries_.data() + bucket_start_[b + 1];
      for (const Entry* en = std::upper_bound(first, last, i, [](int body, const Entry& x) { return body < x.body; });
           en != last; ++en) {
        const int j = en->body;
        if (en->cell[0] != c[0] || en->cell[1] != c[1] || en->cell[2] != c[2]) continue;
        if (!boxes[i].overlaps(boxes[j])) continue;
        // Report only from the cell holding the lower corner of the two boxes' intersection.
        const Vec3 corner = boxes[i].lo.cwiseMax(boxes[j].lo);
        bool home = true;
        for (int k = 0; k < 3 && home; ++k)
          home = std::max(lo[k], int32_t(std::floor((corner[k] - origin_[k]) * inv_cell_))) == c[k];
        if (home && !skip(i, j)) pairs.emplace_back(i, j);
      }
    });
  }
}

template <typename Skip>
void BroadPhase::large_pairs(const std::vector<Aabb>& boxes, Skip skip, std::vector<std::pair<int, int>>& pairs) const {
  // Large bodies against everything.
  const int n = int(boxes.size());
  for (int l : large_)
    for (int j = 0; j < n; ++j) {
      if (j == l || (is_large_[j] && j < l)) continue;
      if (!boxes[l].overlaps(boxes[j])) continue;
      const int a = std::min(l, j), b = std::max(l, j);
      if (!skip(a, b)) pairs.emplace_back(a, b);
    }
}

}  // namespace grainbreak

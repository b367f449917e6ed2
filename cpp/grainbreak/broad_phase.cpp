// Hash-grid construction by counting sort (linear in the number of boxes).
#include "grainbreak/broad_phase.hpp"

#include <algorithm>
#include <cmath>

namespace grainbreak {

void BroadPhase::cell_range(const Aabb& b, int32_t lo[3], int32_t hi[3]) const {
  for (int k = 0; k < 3; ++k) {
    lo[k] = int32_t(std::floor((b.lo[k] - origin_[k]) * inv_cell_));
    hi[k] = int32_t(std::floor((b.hi[k] - origin_[k]) * inv_cell_));
  }
}

void BroadPhase::build(const std::vector<Aabb>& boxes) {
  const int n = int(boxes.size());
  large_.clear();
  is_large_.assign(n, 0);
  if (n == 0) {
    entries_.clear();
    bucket_start_.assign(2, 0);
    num_buckets_ = 1;
    return;
  }
  // Cell size: twice the median of the boxes' largest side (nth_element: linear).
  std::vector<double> sizes(n);
  origin_ = boxes[0].lo;
  for (int i = 0; i < n; ++i) {
    sizes[i] = (boxes[i].hi - boxes[i].lo).maxCoeff();
    origin_ = origin_.cwiseMin(boxes[i].lo);
  }
  std::nth_element(sizes.begin(), sizes.begin() + n / 2, sizes.end());
  const double cell = std::max(2.0 * sizes[n / 2], 1e-12);
  inv_cell_ = 1.0 / cell;

  // Boxes spanning more than 4 cells along any axis stay out of the grid.
  size_t total = 0;
  int32_t lo[3], hi[3];
  for (int i = 0; i < n; ++i) {
    if ((boxes[i].hi - boxes[i].lo).maxCoeff() > 4.0 * cell) {
      is_large_[i] = 1;
      large_.push_back(i);
      continue;
    }
    cell_range(boxes[i], lo, hi);
    total += size_t(hi[0] - lo[0] + 1) * (hi[1] - lo[1] + 1) * (hi[2] - lo[2] + 1);
  }
  num_buckets_ = 1;
  while (num_buckets_ < 2 * total) num_buckets_ <<= 1;

  // Counting sort of (cell, body) entries into buckets.
  bucket_start_.assign(num_buckets_ + 1, 0);
  scratch_bucket_.clear();
  scratch_bucket_.reserve(total);
  unsorted_.clear();
  unsorted_.reserve(total);
  for (int i = 0; i < n; ++i) {
    if (is_large_[i]) continue;
    cell_range(boxes[i], lo, hi);
    for_each_cell(lo, hi, [&](const int32_t c[3]) {
      const uint32_t b = bucket(c);
      ++bucket_start_[b + 1];
      scratch_bucket_.push_back(b);
      unsorted_.push_back(Entry{i, {c[0], c[1], c[2]}});
    });
  }
  for (uint32_t b = 0; b < num_buckets_; ++b) bucket_start_[b + 1] += bucket_start_[b];
  entries_.resize(total);
  fill_.assign(bucket_start_.begin(), bucket_start_.end() - 1);
  for (size_t e = 0; e < total; ++e) entries_[fill_[scratch_bucket_[e]]++] = unsorted_[e];
}

}  // namespace grainbreak

// Greedy row colouring with a bit set of used colours per body, grown as colours are added.
#include "grainbreak/row_colouring.hpp"

#include <algorithm>

namespace grainbreak {

void colour_rows(const std::vector<ContactRow>& rows, int bodies, RowColours& out) {
  // used[i * words + w]: colours 64 w .. 64 w + 63 that body i's rows hold.
  std::size_t words = 1;
  std::vector<uint64_t> used(std::size_t(bodies) * words, 0);
  std::vector<int> colour(rows.size());
  int colours = 0;
  for (std::size_t k = 0; k < rows.size(); ++k) {
    const ContactRow& row = rows[k];
    const uint64_t* a = row.a_responds ? &used[std::size_t(row.a) * words] : nullptr;
    const uint64_t* b = row.b_responds ? &used[std::size_t(row.b) * words] : nullptr;
    int c = -1;
    for (std::size_t w = 0; w < words && c < 0; ++w) {
      const uint64_t taken = (a ? a[w] : 0) | (b ? b[w] : 0);
      if (~taken != 0) c = int(64 * w) + __builtin_ctzll(~taken);
    }
    if (c < 0) {
      // Every colour of the bit sets is taken at these bodies: twice the words.
      std::vector<uint64_t> wider(std::size_t(bodies) * 2 * words, 0);
      for (int i = 0; i < bodies; ++i)
        std::copy_n(&used[std::size_t(i) * words], words, &wider[std::size_t(i) * 2 * words]);
      c = int(64 * words);
      words *= 2;
      used.swap(wider);
    }
    if (row.a_responds) used[std::size_t(row.a) * words + c / 64] |= uint64_t(1) << (c % 64);
    if (row.b_responds) used[std::size_t(row.b) * words + c / 64] |= uint64_t(1) << (c % 64);
    colour[k] = c;
    colours = std::max(colours, c + 1);
  }
  // Stable counting sort by colour.
  out.offsets.assign(colours + 1, 0);
  for (const int c : colour) ++out.offsets[c + 1];
  for (int c = 0; c < colours; ++c) out.offsets[c + 1] += out.offsets[c];
  std::vector<int> next(out.offsets.begin(), out.offsets.end() - 1);
  out.order.resize(rows.size());
  for (std::size_t k = 0; k < rows.size(); ++k) out.order[next[colour[k]]++] = int(k);
}

}  // namespace grainbreak

// Row colouring for a parallel NLGS sweep: no two rows of one colour move the same body.
#pragma once
#include <cstdint>
#include <vector>

#include "grainbreak/nlgs.hpp"

namespace grainbreak {

// A step's rows by colour: solved row i is assembled row order[i]; colour c is solved rows
// offsets[c] .. offsets[c + 1] - 1, assembly order kept inside a colour.
struct RowColours {
  std::vector<int> order;
  std::vector<int> offsets{0};
};

// Greedy colouring in assembly order: each row takes the smallest colour that no earlier row on
// one of its bodies that respond to impulses (ContactRow::a_responds, b_responds) holds. Rows of
// one colour then write disjoint body velocities and read no velocity another writes (a body
// that does not respond keeps its velocity through the sweep), so a colour's rows can be solved
// in any order, or at once, with the same result. `bodies`: the number of bodies.
void colour_rows(const std::vector<ContactRow>& rows, int bodies, RowColours& out);

}  // namespace grainbreak

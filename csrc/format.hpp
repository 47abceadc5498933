// Rows of numbers as text, for the Gmsh 2.2 ASCII writer (fastio/gmsh.py),
// byte for byte as Python's %-formatting writes them (meshio's writer):
// integers as "%d", floats as "%.16e" or as repr() ("%r").
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "arrays.hpp"

namespace odt {

// Room enough for the text of any row: the formatters write into it.
struct RowsText {
  char* data = nullptr;  // big_alloc'd; the caller frees it (big_free)
  std::size_t size = 0;
};

// Row i: table[i][0] seps[0] table[i][1] ... seps[w-2] table[i][w-1] "\n",
// each value as "%d".  rows x w values, row-major.
RowsText int_rows(const index_t* table, std::size_t rows, std::size_t w,
                  const std::vector<std::string>& seps, int threads);

// Row i: (first_id + i) " " v[i][0] " " ... v[i][w-1] "\n", the id as "%d", the
// values as "%.16e" (repr false) or as Python's repr (true).  Returns a null
// data where a value is not finite (Python's words for those are left to it).
RowsText float_rows(std::int64_t first_id, const double* values, std::size_t rows,
                    std::size_t w, bool repr, int threads);

}  // namespace odt

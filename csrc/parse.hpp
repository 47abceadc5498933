// Whitespace-separated numbers from the text of a mesh file (fastio's ASCII
// blocks: Gmsh nodes and elements, Medit sections, VTU data arrays).
//
// The values are those of numpy's np.fromstring(text, sep=" "): doubles
// correctly rounded (std::from_chars, as strtod), integers of an optional sign
// and decimal digits.  A token outside that (a hex float, "1e999", "1.0" where
// integers are read, anything else) makes the parse fail, and the caller falls
// back to numpy, which decides what to make of it.
#pragma once

#include <cstddef>

#include "arrays.hpp"

namespace odt {

// The most numbers size characters can hold (one digit and one space each):
// the room the parsers need in out.
constexpr std::size_t max_numbers(std::size_t size) { return size / 2 + 1; }

// The numbers of text[0, size) into out[0, n); returns n, or -1 at the first
// token that is not a number.  out must hold max_numbers(size) values; only
// the first n are written beyond a few pages (a piece's room is written only
// as far as its numbers go), so the rest costs address space, not memory.
// Parsed on `threads` threads in pieces cut at whitespace, each into its own
// stretch of out, then moved together: one pass over the text, and the result
// does not depend on the thread count.
std::ptrdiff_t parse_doubles(const char* text, std::size_t size, int threads,
                             double* out);
std::ptrdiff_t parse_ints(const char* text, std::size_t size, int threads,
                          index_t* out);

}  // namespace odt

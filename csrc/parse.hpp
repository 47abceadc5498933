// Whitespace-separated numbers from the text of a mesh file (fastio.py's
// ASCII blocks: Gmsh nodes and elements, Medit sections, VTU data arrays).
//
// The values are those of numpy's np.fromstring(text, sep=" "): doubles
// correctly rounded (std::from_chars, as strtod), integers of an optional sign
// and decimal digits.  A token outside that (a hex float, "1e999", "1.0" where
// integers are read, anything else) makes the parse fail, and the caller falls
// back to numpy, which decides what to make of it.
#pragma once

#include <cstddef>
#include <vector>

#include "arrays.hpp"

namespace odt {

// The numbers of text[0, size) into out (cleared first); false at the first
// token that is not one.  Parsed on `threads` threads in pieces split at
// whitespace, joined in order: the result does not depend on the count.
bool parse_doubles(const char* text, std::size_t size, int threads,
                   std::vector<double>& out);
bool parse_ints(const char* text, std::size_t size, int threads,
                std::vector<index_t>& out);

}  // namespace odt

// Base64 (RFC 4648, the standard alphabet with '=' padding) for the inline
// arrays of VTK XML files (fastio/vtu.py): encoding what the .vtu writer
// writes, decoding what the reader reads, and checking that a written file's
// text decodes to the very bytes it was meant to hold.
#pragma once

#include <cstddef>
#include <cstdint>

namespace odt {

// Characters of the encoding of n bytes: 4 per 3 bytes, the last group padded.
constexpr std::size_t b64_encoded_size(std::size_t n) { return (n + 2) / 3 * 4; }

// Encode in[0, n) into out[0, b64_encoded_size(n)), in pieces of whole 3-byte
// groups on `threads` threads (the text does not depend on the count).
void b64_encode(const std::uint8_t* in, std::size_t n, char* out, int threads);

// Decode text[0, size) as CPython's binascii.a2b_base64 does without
// strict_mode (base64.b64decode's default): characters outside the alphabet
// are skipped, decoding stops at the first complete padding.  out must hold
// size / 4 * 3 + 3 bytes.  Returns the decoded length, or -1 where Python
// raises binascii.Error (a lone character or missing padding at the end).
std::ptrdiff_t b64_decode_lenient(const char* text, std::size_t size,
                                  std::uint8_t* out);

// Whether text[0, size) is exactly the padded encoding of expected[0, n): the
// right length, only alphabet characters, '=' only as the last group's padding,
// zero unused bits, and every group decoding to the expected bytes.  Decodes
// (it does not re-encode), on `threads` threads.
bool b64_matches(const char* text, std::size_t size, const std::uint8_t* expected,
                 std::size_t n, int threads);

}  // namespace odt

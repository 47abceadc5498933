#include "base64.hpp"

#include <algorithm>
#include <array>
#include <atomic>
#include <cstring>

#include <thread>
#include <vector>

namespace odt {

namespace {

constexpr char kAlphabet[] =
    "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";

// 6-bit value of each character; 64 for any other byte ('=' included)
constexpr std::array<std::uint8_t, 256> make_table() {
  std::array<std::uint8_t, 256> t{};
  for (auto& v : t) v = 64;
  for (int i = 0; i < 64; ++i) t[static_cast<unsigned char>(kAlphabet[i])] = i;
  return t;
}
constexpr std::array<std::uint8_t, 256> kValue = make_table();

inline std::uint8_t value_of(char c) { return kValue[static_cast<unsigned char>(c)]; }

// The two characters of each 12-bit value: half the lookups of one per 6 bits
struct PairTable {
  char chars[4096][2];
};
const PairTable& pair_table() {
  static const PairTable table = [] {
    PairTable t{};
    for (int v = 0; v < 4096; ++v) {
      t.chars[v][0] = kAlphabet[v >> 6];
      t.chars[v][1] = kAlphabet[v & 63];
    }
    return t;
  }();
  return table;
}

// Whole 3-byte groups in[0, 3 * groups) -> out[0, 4 * groups)
void encode_groups(const std::uint8_t* in, std::size_t groups, char* out) {
  const PairTable& t = pair_table();
  for (std::size_t g = 0; g < groups; ++g, in += 3, out += 4) {
    const std::uint32_t v = (std::uint32_t{in[0]} << 16) |
                            (std::uint32_t{in[1]} << 8) | std::uint32_t{in[2]};
    std::memcpy(out, t.chars[v >> 12], 2);
    std::memcpy(out + 2, t.chars[v & 4095], 2);
  }
}

// Whether the 4-character groups text[0, 4 * groups) decode to
// expected[0, 3 * groups) (no padding among them).
bool match_groups(const char* text, std::size_t groups, const std::uint8_t* expected) {
  for (std::size_t g = 0; g < groups; ++g, text += 4, expected += 3) {
    const std::uint32_t a = value_of(text[0]), b = value_of(text[1]),
                        c = value_of(text[2]), d = value_of(text[3]);
    if ((a | b | c | d) & 64) return false;
    const std::uint32_t v = (a << 18) | (b << 12) | (c << 6) | d;
    if (static_cast<std::uint8_t>(v >> 16) != expected[0] ||
        static_cast<std::uint8_t>(v >> 8) != expected[1] ||
        static_cast<std::uint8_t>(v) != expected[2])
      return false;
  }
  return true;
}

// Run body(lo, hi) over [0, groups) cut into one contiguous piece per thread,
// at least 1 MB of bytes each (parallel_for hands out blocks of at least 16
// items, too coarse for a few large pieces).
template <typename F>
void in_pieces(std::size_t groups, int threads, F&& body) {
  constexpr std::size_t kMinGroups = std::size_t{1} << 18;
  const std::size_t n = std::max<std::size_t>(
      1, std::min<std::size_t>(static_cast<std::size_t>(std::max(threads, 1)),
                               groups / kMinGroups));
  std::vector<std::thread> pool;
  pool.reserve(n - 1);
  for (std::size_t i = 1; i < n; ++i)
    pool.emplace_back([&, i] { body(groups * i / n, groups * (i + 1) / n); });
  body(0, groups / n);
  for (auto& t : pool) t.join();
}

}  // namespace

void b64_encode(const std::uint8_t* in, std::size_t n, char* out, int threads) {
  const std::size_t groups = n / 3;
  in_pieces(groups, threads, [&](std::size_t lo, std::size_t hi) {
    encode_groups(in + 3 * lo, hi - lo, out + 4 * lo);
  });
  const std::size_t rest = n - 3 * groups;
  if (rest == 0) return;
  const std::uint8_t b0 = in[3 * groups];
  const std::uint8_t b1 = rest == 2 ? in[3 * groups + 1] : 0;
  char* o = out + 4 * groups;
  o[0] = kAlphabet[b0 >> 2];
  o[1] = kAlphabet[((b0 & 3) << 4) | (b1 >> 4)];
  o[2] = rest == 2 ? kAlphabet[(b1 & 15) << 2] : '=';
  o[3] = '=';
}

std::ptrdiff_t b64_decode_lenient(const char* text, std::size_t size,
                                  std::uint8_t* out) {
  // CPython's loop, character by character, with a shortcut for the common
  // case of four alphabet characters at the start of a group
  std::uint8_t* o = out;
  int quad_pos = 0, pads = 0;
  std::uint32_t left = 0;
  std::size_t i = 0;
  while (i < size) {
    if (quad_pos == 0 && i + 4 <= size) {
      const std::uint32_t a = value_of(text[i]), b = value_of(text[i + 1]),
                          c = value_of(text[i + 2]), d = value_of(text[i + 3]);
      if (!((a | b | c | d) & 64)) {
        const std::uint32_t v = (a << 18) | (b << 12) | (c << 6) | d;
        o[0] = static_cast<std::uint8_t>(v >> 16);
        o[1] = static_cast<std::uint8_t>(v >> 8);
        o[2] = static_cast<std::uint8_t>(v);
        o += 3;
        i += 4;
        pads = 0;
        continue;
      }
    }
    const char ch = text[i++];
    if (ch == '=') {
      // a complete padding ends the data; a stray '=' is skipped
      if (quad_pos >= 2 && quad_pos + ++pads >= 4) return o - out;
      continue;
    }
    const std::uint32_t v = value_of(ch);
    if (v >= 64) continue;  // not in the alphabet: skipped
    pads = 0;
    switch (quad_pos) {
      case 0:
        quad_pos = 1;
        left = v;
        break;
      case 1:
        quad_pos = 2;
        *o++ = static_cast<std::uint8_t>((left << 2) | (v >> 4));
        left = v & 0x0f;
        break;
      case 2:
        quad_pos = 3;
        *o++ = static_cast<std::uint8_t>((left << 4) | (v >> 2));
        left = v & 0x03;
        break;
      default:
        quad_pos = 0;
        *o++ = static_cast<std::uint8_t>((left << 6) | v);
        left = 0;
        break;
    }
  }
  return quad_pos == 0 ? o - out : -1;
}

bool b64_matches(const char* text, std::size_t size, const std::uint8_t* expected,
                 std::size_t n, int threads) {
  if (size != b64_encoded_size(n)) return false;
  const std::size_t groups = n / 3;
  std::atomic<bool> ok{true};
  in_pieces(groups, threads, [&](std::size_t lo, std::size_t hi) {
    if (!match_groups(text + 4 * lo, hi - lo, expected + 3 * lo))
      ok.store(false, std::memory_order_relaxed);
  });
  if (!ok.load()) return false;
  const std::size_t rest = n - 3 * groups;
  if (rest == 0) return true;
  const char* t = text + 4 * groups;
  const std::uint32_t a = value_of(t[0]), b = value_of(t[1]);
  if ((a | b) & 64 || t[3] != '=') return false;
  const std::uint8_t b0 = expected[3 * groups];
  if (static_cast<std::uint8_t>((a << 2) | (b >> 4)) != b0) return false;
  if (rest == 1) return (b & 15) == 0 && t[2] == '=';
  const std::uint32_t c = value_of(t[2]);
  if (c & 64 || (c & 3) != 0) return false;
  const std::uint8_t b1 = expected[3 * groups + 1];
  return static_cast<std::uint8_t>(((b & 15) << 4) | (c >> 2)) == b1;
}

}  // namespace odt

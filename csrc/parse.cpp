#include "parse.hpp"

#include <algorithm>
#include <charconv>
#include <cstdint>
#include <cstring>
#include <system_error>
#include <thread>
#include <vector>

namespace odt {

namespace {

// numpy's sep=" " skips any whitespace, as isspace does in the C locale
inline bool is_space(char c) {
  return c == ' ' || static_cast<unsigned char>(c - '\t') < 5;  // \t\n\v\f\r
}

inline bool is_digit(char c) { return static_cast<unsigned char>(c - '0') < 10; }

// strtod takes one plus sign; from_chars none ("+-1" stays refused)
inline const char* unsigned_part(const char* p, const char* end) {
  if (p < end && *p == '+') {
    ++p;
    if (p < end && (*p == '-' || *p == '+')) return nullptr;
  }
  return p;
}

// Parse one token starting at p into v; the position after it, or nullptr.
inline const char* one(const char* p, const char* end, double& v) {
  p = unsigned_part(p, end);
  if (p == nullptr) return nullptr;
  const auto r = std::from_chars(p, end, v, std::chars_format::general);
  return r.ec == std::errc() ? r.ptr : nullptr;
}
inline const char* one(const char* p, const char* end, index_t& v) {
  p = unsigned_part(p, end);
  if (p == nullptr) return nullptr;
  // up to 18 digits cannot overflow, so they are summed here (mesh indices
  // are short); longer ones go to from_chars, which refuses what does not fit
  const char* q = p + (p < end && *p == '-');
  const char* digits = q;
  std::uint64_t acc = 0;
  if (end - q >= 8) {
    // up to 7 digits at once: eight characters as one word (SWAR), the digits
    // before the first other character summed by three multiplications
    std::uint64_t word;
    std::memcpy(&word, q, 8);
    const std::uint64_t x = word - 0x3030303030303030u;  // a digit: its value
    // high bit of each byte that is not a digit (the first one is exact:
    // only the bytes after it can see a borrow or carry)
    const std::uint64_t other = ((x + 0x7676767676767676u) | x) & 0x8080808080808080u;
    if (other != 0 && (other & 0x80) == 0) {
      const int k = __builtin_ctzll(other) / 8;  // 1..7 digits
      std::uint64_t v8 = x << (8 * (8 - k));  // leading zeros in the low bytes
      v8 = (v8 * 10 + (v8 >> 8)) & 0x00FF00FF00FF00FFu;
      v8 = (v8 * 100 + (v8 >> 16)) & 0x0000FFFF0000FFFFu;
      v8 = (v8 * 10000 + (v8 >> 32)) & 0xFFFFFFFFu;
      v = digits != p ? -static_cast<index_t>(v8) : static_cast<index_t>(v8);
      return q + k;
    }
  }
  while (q < end && q - digits < 18 && is_digit(*q)) {
    acc = acc * 10 + static_cast<unsigned>(*q - '0');
    ++q;
  }
  if (q < end && is_digit(*q)) {
    const auto r = std::from_chars(p, end, v, 10);
    return r.ec == std::errc() ? r.ptr : nullptr;
  }
  if (q == digits) return nullptr;
  v = digits != p ? -static_cast<index_t>(acc) : static_cast<index_t>(acc);
  return q;
}

// The numbers of [p, end) into out; their count, or -1
template <typename T>
std::ptrdiff_t parse_piece(const char* p, const char* end, T* out) {
  T* o = out;
  for (;;) {
    while (p < end && is_space(*p)) ++p;
    if (p == end) return o - out;
    const char* q = one(p, end, *o);
    // a token ends at whitespace or at the end ("1.5x" is not a number)
    if (q == nullptr || q == p || (q < end && !is_space(*q))) return -1;
    ++o;
    p = q;
  }
}

template <typename T>
std::ptrdiff_t parse_all(const char* text, std::size_t size, int threads, T* out) {
  const char* end = text + size;
  // pieces of at least 1 MB, cut at whitespace
  const std::size_t piece = std::size_t{1} << 20;
  const std::size_t n = std::max<std::size_t>(
      1, std::min<std::size_t>(static_cast<std::size_t>(std::max(threads, 1)),
                               size / piece));
  if (n == 1) return parse_piece(text, end, out);
  std::vector<const char*> cut(n + 1, end);
  cut[0] = text;
  for (std::size_t i = 1; i < n; ++i) {
    const char* c = std::max(cut[i - 1], text + size * i / n);
    while (c < end && !is_space(*c)) ++c;
    cut[i] = c;
  }
  // piece i writes from the most numbers the text before it can hold, so the
  // stretches never overlap; then each moves down to follow the one before
  std::vector<std::size_t> room(n);
  std::vector<std::ptrdiff_t> count(n, -1);
  for (std::size_t i = 0; i < n; ++i)
    room[i] = i == 0 ? 0 : max_numbers(static_cast<std::size_t>(cut[i] - text));
  std::vector<std::thread> pool;
  pool.reserve(n - 1);
  for (std::size_t i = 1; i < n; ++i) {
    pool.emplace_back(
        [&, i] { count[i] = parse_piece(cut[i], cut[i + 1], out + room[i]); });
  }
  count[0] = parse_piece(cut[0], cut[1], out);
  for (auto& t : pool) t.join();
  std::size_t total = 0;
  for (std::size_t i = 0; i < n; ++i) {
    if (count[i] < 0) return -1;
    if (total != room[i])
      std::memmove(out + total, out + room[i], sizeof(T) * count[i]);
    total += static_cast<std::size_t>(count[i]);
  }
  return static_cast<std::ptrdiff_t>(total);
}

}  // namespace

std::ptrdiff_t parse_doubles(const char* text, std::size_t size, int threads,
                             double* out) {
  return parse_all(text, size, threads, out);
}

std::ptrdiff_t parse_ints(const char* text, std::size_t size, int threads,
                          index_t* out) {
  return parse_all(text, size, threads, out);
}

}  // namespace odt

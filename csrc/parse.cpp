#include "parse.hpp"

#include <algorithm>
#include <charconv>
#include <system_error>
#include <thread>

namespace odt {

namespace {

// numpy's sep=" " skips any whitespace, as isspace does in the C locale
inline bool is_space(char c) {
  return c == ' ' || c == '\n' || c == '\t' || c == '\r' || c == '\v' || c == '\f';
}

// Parse one token [p, end) into v; the position after it, or nullptr.
// strtod takes one plus sign; from_chars none ("+-1" stays refused)
inline const char* unsigned_part(const char* p, const char* end) {
  if (p < end && *p == '+') {
    ++p;
    if (p < end && (*p == '-' || *p == '+')) return nullptr;
  }
  return p;
}

inline const char* one(const char* p, const char* end, double& v) {
  p = unsigned_part(p, end);
  if (p == nullptr) return nullptr;
  const auto r = std::from_chars(p, end, v, std::chars_format::general);
  return r.ec == std::errc() ? r.ptr : nullptr;
}
inline const char* one(const char* p, const char* end, index_t& v) {
  p = unsigned_part(p, end);
  if (p == nullptr) return nullptr;
  const auto r = std::from_chars(p, end, v, 10);
  return r.ec == std::errc() ? r.ptr : nullptr;
}

template <typename T>
bool parse_piece(const char* p, const char* end, std::vector<T>& out) {
  out.reserve(static_cast<std::size_t>(end - p) / 6 + 1);
  for (;;) {
    while (p < end && is_space(*p)) ++p;
    if (p == end) return true;
    T v;
    const char* q = one(p, end, v);
    // a token ends at whitespace or at the end ("1.5x" is not a number)
    if (q == nullptr || q == p || (q < end && !is_space(*q))) return false;
    out.push_back(v);
    p = q;
  }
}

template <typename T>
bool parse_all(const char* text, std::size_t size, int threads, std::vector<T>& out) {
  out.clear();
  const char* end = text + size;
  // pieces of at least 1 MB, cut at whitespace
  const std::size_t piece = std::size_t{1} << 20;
  const std::size_t n =
      std::max<std::size_t>(1, std::min<std::size_t>(threads, size / piece));
  if (n <= 1) return parse_piece(text, end, out);
  std::vector<const char*> cut(n + 1, end);
  cut[0] = text;
  for (std::size_t i = 1; i < n; ++i) {
    const char* c = std::max(cut[i - 1], text + size * i / n);
    while (c < end && !is_space(*c)) ++c;
    cut[i] = c;
  }
  std::vector<std::vector<T>> parts(n);
  std::vector<char> ok(n, 0);
  std::vector<std::thread> pool;
  for (std::size_t i = 1; i < n; ++i) {
    pool.emplace_back([&, i] { ok[i] = parse_piece(cut[i], cut[i + 1], parts[i]); });
  }
  ok[0] = parse_piece(cut[0], cut[1], parts[0]);
  for (auto& t : pool) t.join();
  std::size_t total = 0;
  for (std::size_t i = 0; i < n; ++i) {
    if (!ok[i]) return false;
    total += parts[i].size();
  }
  out.reserve(total);
  for (auto& part : parts) out.insert(out.end(), part.begin(), part.end());
  return true;
}

}  // namespace

bool parse_doubles(const char* text, std::size_t size, int threads,
                   std::vector<double>& out) {
  return parse_all(text, size, threads, out);
}

bool parse_ints(const char* text, std::size_t size, int threads,
                std::vector<index_t>& out) {
  return parse_all(text, size, threads, out);
}

}  // namespace odt

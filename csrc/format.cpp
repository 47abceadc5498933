#include "format.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstring>
#include <thread>

#include "memory.hpp"

namespace odt {

namespace {

inline char* put_int(char* o, std::int64_t v) {
  return std::to_chars(o, o + 21, v).ptr;
}

// "%.16e": correctly rounded both ways (to_chars and Python's dtoa), the
// exponent of at least two digits in both
inline char* put_e16(char* o, double v) {
  return std::to_chars(o, o + 32, v, std::chars_format::scientific, 16).ptr;
}

// repr(v) of a finite double: the shortest digits that read back as v (both
// to_chars and Python pick the nearest of those), laid out as Python's
// float_repr: fixed notation for a decimal exponent in [-4, 16), with ".0"
// where there is no fraction; else d.ddde+XX
inline char* put_repr(char* o, double v) {
  char sci[40];
  const char* end = std::to_chars(sci, sci + sizeof sci, v,
                                  std::chars_format::scientific).ptr;
  const char* p = sci;
  if (*p == '-') *o++ = *p++;
  char digits[24];
  int n = 0;
  for (; *p != 'e'; ++p)
    if (*p != '.') digits[n++] = *p;
  int exp = 0;
  std::from_chars(p + 1 + (p[1] == '+'), end, exp);
  const int decpt = exp + 1;  // v = 0.digits x 10^decpt
  if (decpt <= -4 || decpt > 16) {
    *o++ = digits[0];
    if (n > 1) {
      *o++ = '.';
      std::memcpy(o, digits + 1, n - 1);
      o += n - 1;
    }
    *o++ = 'e';
    *o++ = exp < 0 ? '-' : '+';
    const int a = exp < 0 ? -exp : exp;
    if (a < 10) *o++ = '0';
    return std::to_chars(o, o + 4, a).ptr;
  }
  if (decpt <= 0) {
    *o++ = '0';
    *o++ = '.';
    std::memset(o, '0', -decpt);
    o += -decpt;
    std::memcpy(o, digits, n);
    return o + n;
  }
  if (decpt >= n) {
    std::memcpy(o, digits, n);
    o += n;
    std::memset(o, '0', decpt - n);
    o += decpt - n;
    *o++ = '.';
    *o++ = '0';
    return o;
  }
  std::memcpy(o, digits, decpt);
  o += decpt;
  *o++ = '.';
  std::memcpy(o, digits + decpt, n - decpt);
  return o + (n - decpt);
}

// Rows [0, rows) formatted by row(i, out) -> end, each at most `most` chars:
// pieces of rows on threads, each into its own stretch, then moved together.
template <typename Row>
RowsText format_rows(std::size_t rows, std::size_t most, int threads, Row&& row) {
  const std::size_t n = std::max<std::size_t>(
      1, std::min<std::size_t>(static_cast<std::size_t>(std::max(threads, 1)),
                               rows / 65536));
  RowsText out;
  out.data = big_alloc<char>(rows * most + 1);
  std::vector<std::size_t> used(n, 0);
  auto piece = [&](std::size_t k) {
    const std::size_t lo = rows * k / n, hi = rows * (k + 1) / n;
    char* start = out.data + lo * most;
    char* o = start;
    for (std::size_t i = lo; i < hi; ++i) o = row(i, o);
    used[k] = static_cast<std::size_t>(o - start);
  };
  std::vector<std::thread> pool;
  pool.reserve(n - 1);
  for (std::size_t k = 1; k < n; ++k) pool.emplace_back(piece, k);
  piece(0);
  for (auto& t : pool) t.join();
  for (std::size_t k = 0; k < n; ++k) {
    const char* from = out.data + (rows * k / n) * most;
    if (from != out.data + out.size) std::memmove(out.data + out.size, from, used[k]);
    out.size += used[k];
  }
  return out;
}

}  // namespace

RowsText int_rows(const index_t* table, std::size_t rows, std::size_t w,
                  const std::vector<std::string>& seps, int threads) {
  std::size_t most = 1 + 20 * w;
  for (const auto& s : seps) most += s.size();
  return format_rows(rows, most, threads, [&](std::size_t i, char* o) {
    const index_t* r = table + i * w;
    for (std::size_t j = 0; j < w; ++j) {
      o = put_int(o, r[j]);
      if (j + 1 < w) {
        std::memcpy(o, seps[j].data(), seps[j].size());
        o += seps[j].size();
      }
    }
    *o++ = '\n';
    return o;
  });
}

RowsText float_rows(std::int64_t first_id, const double* values, std::size_t rows,
                    std::size_t w, bool repr, int threads) {
  for (std::size_t k = 0; k < rows * w; ++k)
    if (!std::isfinite(values[k])) return {};
  const std::size_t most = 21 + 26 * w + 1;
  return format_rows(rows, most, threads, [&](std::size_t i, char* o) {
    o = put_int(o, first_id + static_cast<std::int64_t>(i));
    const double* r = values + i * w;
    for (std::size_t j = 0; j < w; ++j) {
      *o++ = ' ';
      o = repr ? put_repr(o, r[j]) : put_e16(o, r[j]);
    }
    *o++ = '\n';
    return o;
  });
}

}  // namespace odt

// Bindings of the text parser (parse.cpp) for fastio's ASCII blocks and of
// base64 (base64.cpp) for its .vtu arrays.  Registered by bindings.cpp's
// NB_MODULE.
#include <Python.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <algorithm>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "base64.hpp"
#include "format.hpp"
#include "bind_util.hpp"
#include "parse.hpp"

namespace nb = nanobind;
using namespace odt::bind;

namespace {

// text[start, stop) of a bytes object, stop -1 for its end.
std::pair<const char*, std::size_t> span_of(const nb::bytes& text, std::size_t start,
                                            std::ptrdiff_t stop) {
  const std::size_t end = stop < 0 ? text.size() : static_cast<std::size_t>(stop);
  require(start <= end && end <= text.size(), "text range out of bounds");
  return {text.c_str() + start, end - start};
}

// The numbers of text as a new 1-D array, None at a token that is not one.
// The array owns room for max_numbers(size) values, of which the parse
// touches only what it writes (address space, not memory).
template <typename T, typename Parse>
nb::object parse_into_array(const char* text, std::size_t size, int threads,
                            Parse parse) {
  T* data = odt::big_alloc<T>(odt::max_numbers(size));
  nb::capsule owner(data, [](void* p) noexcept { odt::big_free(p); });
  std::ptrdiff_t n;
  {
    nb::gil_scoped_release release;  // the bytes object is immutable
    n = parse(text, size, threads, data);
  }
  if (n < 0) return nb::none();
  return nb::cast(Out<T>(data, {static_cast<std::size_t>(n)}, owner));
}

using Bytes1D = In<std::uint8_t, nb::ndim<1>>;

// The characters of a bytes or an ASCII str without a copy; false for a str
// with other characters (base64.b64decode raises on those).
bool text_of(const nb::handle& text, const char*& data, std::size_t& size) {
  if (PyBytes_Check(text.ptr())) {
    data = PyBytes_AS_STRING(text.ptr());
    size = static_cast<std::size_t>(PyBytes_GET_SIZE(text.ptr()));
    return true;
  }
  if (PyUnicode_Check(text.ptr()) && PyUnicode_IS_ASCII(text.ptr())) {
    data = static_cast<const char*>(PyUnicode_DATA(text.ptr()));
    size = static_cast<std::size_t>(PyUnicode_GET_LENGTH(text.ptr()));
    return true;
  }
  if (PyUnicode_Check(text.ptr())) return false;
  throw nb::type_error("expected bytes or str");
}

// A new bytes object of n bytes, to be filled before anyone else sees it.
nb::bytes new_bytes(std::size_t n, char*& data) {
  nb::bytes out(nullptr, n);
  data = PyBytes_AS_STRING(out.ptr());
  return out;
}

// A RowsText as a 1-D uint8 array owning its buffer; None for a null one.
nb::object text_array(odt::RowsText text) {
  if (text.data == nullptr) return nb::none();
  nb::capsule owner(text.data, [](void* p) noexcept { odt::big_free(p); });
  return nb::cast(Out<std::uint8_t>(reinterpret_cast<std::uint8_t*>(text.data),
                                    {text.size}, owner));
}

}  // namespace

void bind_io(nb::module_& m) {
  m.def(
      "parse_numbers",
      [](const nb::bytes& text, bool ints, int threads, std::size_t start,
         std::ptrdiff_t stop) {
        require(threads >= 1, "parse_numbers: threads must be >= 1");
        const auto [data, size] = span_of(text, start, stop);
        return ints ? parse_into_array<index_t>(data, size, threads, odt::parse_ints)
                    : parse_into_array<double>(data, size, threads, odt::parse_doubles);
      },
      nb::arg("text"), nb::arg("ints"), nb::arg("threads"), nb::arg("start") = 0,
      nb::arg("stop") = -1,
      "Whitespace-separated numbers of text[start:stop] (stop -1: to the end) as "
      "float64 (or int64 with ints), as np.fromstring(text, sep=' ') gives them; "
      "None at a token that is not one (a hex float, an integer with a point, ...).");
  m.def(
      "b64encode",
      [](const Bytes1D& data, int threads) {
        require(threads >= 1, "b64encode: threads must be >= 1");
        char* out;
        nb::bytes text = new_bytes(odt::b64_encoded_size(data.shape(0)), out);
        {
          nb::gil_scoped_release release;
          odt::b64_encode(data.data(), data.shape(0), out, threads);
        }
        return text;
      },
      nb::arg("data"), nb::arg("threads"),
      "base64.b64encode of a uint8 array's bytes, on `threads` threads.");
  m.def(
      "b64decode",
      [](const nb::handle& text) -> nb::object {
        const char* data;
        std::size_t size;
        if (!text_of(text, data, size)) return nb::none();
        std::vector<std::uint8_t> out(size / 4 * 3 + 3);
        std::ptrdiff_t n;
        {
          nb::gil_scoped_release release;  // bytes and str are immutable
          n = odt::b64_decode_lenient(data, size, out.data());
        }
        if (n < 0) return nb::none();
        return nb::bytes(reinterpret_cast<const char*>(out.data()),
                         static_cast<std::size_t>(n));
      },
      nb::arg("text"),
      "base64.b64decode(text) (bytes, or a str of ASCII characters); None where "
      "it raises (a broken end, a str with other characters).");
  m.def(
      "b64encode_into",
      [](const Bytes1D& data, InOut<std::uint8_t, nb::ndim<1>> out, int threads) {
        require(threads >= 1, "b64encode_into: threads must be >= 1");
        const std::size_t n = odt::b64_encoded_size(data.shape(0));
        require(out.shape(0) >= n, "b64encode_into: out is too short");
        {
          nb::gil_scoped_release release;
          odt::b64_encode(data.data(), data.shape(0),
                          reinterpret_cast<char*>(out.data()), threads);
        }
        return n;
      },
      nb::arg("data"), nb::arg("out"), nb::arg("threads"),
      "base64.b64encode of a uint8 array's bytes into out's first characters; "
      "returns how many.");
  m.def(
      "b64_matches",
      [](const Bytes1D& text, const Bytes1D& expected, int threads) {
        require(threads >= 1, "b64_matches: threads must be >= 1");
        nb::gil_scoped_release release;
        return odt::b64_matches(reinterpret_cast<const char*>(text.data()),
                                text.shape(0), expected.data(), expected.shape(0),
                                threads);
      },
      nb::arg("text"), nb::arg("expected"), nb::arg("threads"),
      "Whether the characters of text (a uint8 array) are exactly "
      "base64.b64encode(expected's bytes), checked by decoding them.");
  m.def(
      "count_byte",
      [](const nb::bytes& text, int byte, std::size_t start, std::ptrdiff_t stop) {
        require(0 <= byte && byte < 256, "count_byte: byte must be 0..255");
        const auto [data, size] = span_of(text, start, stop);
        nb::gil_scoped_release release;
        return static_cast<std::size_t>(
            std::count(data, data + size, static_cast<char>(byte)));
      },
      nb::arg("text"), nb::arg("byte"), nb::arg("start") = 0, nb::arg("stop") = -1,
      "text[start:stop].count(bytes([byte])) (stop -1: to the end), at memory "
      "speed.");
  m.def(
      "int_rows_text",
      [](const In<index_t, nb::ndim<2>>& table, const std::vector<std::string>& seps,
         int threads) {
        require(threads >= 1, "int_rows_text: threads must be >= 1");
        const std::size_t w = table.shape(1);
        require(w >= 1 && seps.size() == w - 1,
                "int_rows_text: one separator between each two columns");
        odt::RowsText text;
        {
          nb::gil_scoped_release release;
          text = odt::int_rows(table.data(), table.shape(0), w, seps, threads);
        }
        return text_array(text);
      },
      nb::arg("table"), nb::arg("seps"), nb::arg("threads"),
      "The rows of an int64 table as text (a uint8 array): the values as '%d', "
      "seps[j] between columns j and j + 1, a newline after each row.");
  m.def(
      "float_rows_text",
      [](std::int64_t first_id, const In<double, nb::ndim<2>>& values, bool repr,
         int threads) {
        require(threads >= 1, "float_rows_text: threads must be >= 1");
        odt::RowsText text;
        {
          nb::gil_scoped_release release;
          text = odt::float_rows(first_id, values.data(), values.shape(0),
                                 values.shape(1), repr, threads);
        }
        return text_array(text);
      },
      nb::arg("first_id"), nb::arg("values"), nb::arg("repr"), nb::arg("threads"),
      "Rows 'id v0 v1 ...' as text (a uint8 array): ids from first_id as '%d', "
      "values as '%.16e', or as repr() with repr; None if a value is not finite.");
}

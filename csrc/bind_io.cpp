// Binding of the text parser (parse.cpp) for fastio.py's ASCII blocks.
// Registered by bindings.cpp's NB_MODULE.
#include <utility>
#include <vector>

#include "bind_util.hpp"
#include "parse.hpp"

namespace nb = nanobind;
using namespace odt::bind;

namespace {

// A 1-D numpy array that owns the vector's storage (no copy).
template <typename T>
nb::object owned_array(std::vector<T>&& values) {
  auto* held = new std::vector<T>(std::move(values));
  nb::capsule owner(held, [](void* p) noexcept { delete static_cast<std::vector<T>*>(p); });
  return nb::cast(Out<T>(held->data(), {held->size()}, owner));
}

template <typename T, typename Parse>
nb::object parse_into_array(const nb::bytes& text, int threads, Parse parse) {
  std::vector<T> values;
  bool ok;
  {
    nb::gil_scoped_release release;  // the bytes object is immutable
    ok = parse(text.c_str(), text.size(), threads, values);
  }
  if (!ok) return nb::none();
  return owned_array(std::move(values));
}

}  // namespace

void bind_io(nb::module_& m) {
  m.def(
      "parse_numbers",
      [](const nb::bytes& text, bool ints, int threads) {
        require(threads >= 1, "parse_numbers: threads must be >= 1");
        return ints ? parse_into_array<index_t>(text, threads, odt::parse_ints)
                    : parse_into_array<double>(text, threads, odt::parse_doubles);
      },
      nb::arg("text"), nb::arg("ints"), nb::arg("threads"),
      "Whitespace-separated numbers of text as float64 (or int64 with ints), as "
      "np.fromstring(text, sep=' ') gives them; None at a token that is not one "
      "(a hex float, an integer with a point, ...).");
}

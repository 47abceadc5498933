"""The compiled text parser (csrc/parse.cpp) against numpy's np.fromstring.

fastio reads every ASCII block through it; wherever it gives an array, that
array must be np.fromstring's, value for value and dtype for dtype; where it
refuses a token (None), numpy parses the block as before.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from odt_cli.engine import core
from odt_cli.fastio._text import _numbers

_core = core.load()


def numpy_parse(text: bytes, ints: bool) -> np.ndarray | None:
    """np.fromstring's array, or None where it warns or raises (fastio: Unsupported)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            return np.fromstring(text, dtype=np.int64 if ints else np.float64, sep=" ")
        except (ValueError, DeprecationWarning):
            return None


def assert_agrees(text: bytes, ints: bool, threads: int = 2) -> np.ndarray | None:
    got = _core.parse_numbers(text, ints, threads)
    if got is not None:
        ref = numpy_parse(text, ints)
        assert ref is not None, text
        assert got.dtype == ref.dtype
        np.testing.assert_array_equal(got, ref)
    return got


@pytest.mark.parametrize("fmt", ["%r", "%.17g", "%.6e", "%.3f", "%g"])
def test_floats_equal_numpy(fmt: str) -> None:
    rng = np.random.default_rng(7)
    x = rng.standard_normal(20_000) * 10.0 ** rng.integers(-300, 300, 20_000)
    x[:5] = [0.0, -0.0, 1.0, -1.0, 5e-324]
    sep = ["\n", " ", "\t", " \r\n "]
    text = "".join(fmt % float(v) + sep[i % 4] for i, v in enumerate(x)).encode()
    got = assert_agrees(text, ints=False)
    assert got is not None and len(got) == len(x)


def test_ints_equal_numpy() -> None:
    rng = np.random.default_rng(8)
    v = rng.integers(-(2**63), 2**63 - 1, 20_000, dtype=np.int64)
    text = " ".join(
        ("+" if i % 7 == 0 and n >= 0 else "") + str(n) for i, n in enumerate(v)
    )
    got = assert_agrees(text.encode(), ints=True)
    assert got is not None and np.array_equal(got, v)


@pytest.mark.parametrize("threads", [1, 2, 3])
def test_short_ints_of_every_length_equal_numpy(threads: int) -> None:
    """Up to 7 digits are read eight characters at a time: every length, sign,
    leading zeros and separator, near the end of the text too, in pieces."""
    rng = np.random.default_rng(9)
    n = 150_000  # above 1 MB of text: several pieces
    digits = rng.integers(1, 21, n)
    seps = [" ", "\n", "\t", " \r\n", "  "]
    tokens = []
    for i, k in enumerate(digits):
        body = "".join(str(d) for d in rng.integers(0, 10, int(k)))
        sign = ("-", "+", "", "")[i % 4]
        tokens.append(sign + body + seps[i % 5])
    for tail in ("7", "-12", "1234567", "12345678", "+0001"):
        text = ("".join(tokens) + tail).encode()
        got = assert_agrees(text, ints=True, threads=threads)
        if got is None:  # some 19-20 digit token does not fit int64: numpy's call
            assert numpy_parse(text, True) is None or digits.max() >= 19
        else:
            assert len(got) == n + 1 and got[-1] == int(tail)
    short = "".join(t for t, k in zip(tokens, digits, strict=True) if k < 19)
    got = assert_agrees(short.encode(), ints=True, threads=threads)
    assert got is not None and len(got) == int((digits < 19).sum())


@pytest.mark.parametrize("text", [b"12a 3", b"1-2", b"123456-", b"-a1", b"1234567a"])
def test_digits_then_other_characters_are_refused(text: bytes) -> None:
    assert _core.parse_numbers(text + b" 1 2 3 4 5 6 7 8", True, 1) is None


def test_pieces_join_in_order() -> None:
    """Blocks above 1 MB are parsed in pieces: same array for any thread count."""
    text = ("\n".join(f"{i} {i * 0.5:.3f}" for i in range(400_000))).encode()
    arrays = [_core.parse_numbers(text, False, t) for t in (1, 2, 3, 8)]
    for a in arrays[1:]:
        np.testing.assert_array_equal(a, arrays[0])
    np.testing.assert_array_equal(arrays[0][::2], np.arange(400_000))
    ints = (" ".join(str(i) for i in range(300_000))).encode()
    for t in (1, 2, 3, 8):
        np.testing.assert_array_equal(
            _core.parse_numbers(ints, True, t), np.arange(300_000)
        )


@pytest.mark.parametrize(
    ("text", "ints"),
    [
        (b"1 2 x", False),
        (b"1 2 x", True),
        (b"1.5x 2", False),
        (b"0x1p3", False),
        (b"+-1", False),
        (b"++1", True),
        (b"1.0 2", True),
        (b"1e999", False),
        (b"99999999999999999999", True),
        (b"-", True),
    ],
)
def test_refused_tokens_go_to_numpy(text: bytes, ints: bool) -> None:
    assert _core.parse_numbers(text, ints, 1) is None
    # and fastio then gives numpy's answer (an array, or numpy's own error)
    ref = numpy_parse(text, ints)
    dtype = np.int64 if ints else np.float64
    if ref is None:
        with pytest.raises((ValueError, DeprecationWarning)):
            with warnings.catch_warnings():
                warnings.simplefilter("error")
                _numbers(text, dtype)
    else:
        np.testing.assert_array_equal(_numbers(text, dtype), ref)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(allow_nan=False, width=64), max_size=50), st.booleans())
def test_any_float_list(values: list[float], spaced: bool) -> None:
    sep = "\n  " if spaced else " "
    text = sep.join(repr(v) for v in values).encode()
    got = assert_agrees(text, ints=False, threads=1)
    if values:
        assert got is not None and len(got) == len(values)


def test_a_range_parses_as_its_slice() -> None:
    """Sections of a file are parsed in place: text[start:stop], never a copy."""
    rng = np.random.default_rng(11)
    text = (" ".join(str(v) for v in rng.integers(-999, 99_999, 400_000))).encode()
    for start, stop in [(0, len(text)), (1, 9), (3, 2_000_001), (5, 5), (17, -1)]:
        end = len(text) if stop == -1 else stop
        for ints in (True, False):
            got = _core.parse_numbers(text, ints, 2, start, stop)
            ref = _core.parse_numbers(text[start:end], ints, 2)
            np.testing.assert_array_equal(got, ref)
            assert got.dtype == ref.dtype
        assert _core.count_byte(text, ord(" "), start, stop) == text[start:end].count(
            b" "
        )
    for start, stop in [(2, 1), (0, len(text) + 1), (len(text) + 1, -1)]:
        with pytest.raises(ValueError):
            _core.parse_numbers(text, True, 1, start, stop)


@pytest.mark.parametrize("compiled", [True, False])
def test_numbers_of_a_range_whatever_parses_them(monkeypatch, compiled) -> None:
    from odt_cli.fastio import _text

    if not compiled:
        monkeypatch.setattr(_text, "_compiled_parser", lambda: None)
    buf = b"$Nodes\n2\n1 0.5 1e3\n2 -0 7\n  \n$EndNodes\n"
    start = buf.index(b"1 0.5")
    stop = buf.index(b"$End")
    np.testing.assert_array_equal(
        _numbers(buf, np.float64, start, stop), [1, 0.5, 1e3, 2, -0.0, 7]
    )
    blank = buf.index(b"  \n")
    for lo, hi in [(blank, blank + 3), (blank, blank)]:  # nothing but whitespace
        got = _numbers(buf, np.int64, lo, hi)
        assert got.dtype == np.int64 and got.size == 0

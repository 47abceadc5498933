"""The compiled row formatters (csrc/format.cpp) against Python's %-formatting.

The Gmsh 2.2 writer must give meshio's bytes, which are Python's ``"%d"``,
``"%.16e"`` and ``"%r"`` of each value; the core's text must be exactly that,
or ``None`` (a value that is not finite) so that Python formats it.
"""

from __future__ import annotations

import filecmp
import struct

import numpy as np
import pytest

from odt_cli import io as odt_io
from odt_cli.engine import core
from odt_cli.fastio import _text
from odt_cli.io import write_mesh

from .conftest import carved_two_region

_core = core.load()

# decimal exponents where repr switches notation, integers around 2**53,
# subnormals, signed zeros, and values whose shortest digits are long
SPECIAL = [0.0, -0.0, 1.0, -1.0, 5e-324, 2.2250738585072014e-308, 1e16, 1e15]
SPECIAL += [9999999999999998.0, 1e-4, 9.999999999999999e-05, 1e-5, 0.1, 1 / 3]
SPECIAL += [2.0**53, 2.0**53 + 2, 1.7976931348623157e308, 123456789.125, 100.0]


def floats(n: int, seed: int) -> np.ndarray:
    """Uniform bit patterns (every exponent), scaled normals, plain fractions."""
    rng = np.random.default_rng(seed)
    bits = rng.integers(0, 2**64, n, dtype=np.uint64).view(np.float64)
    scaled = rng.standard_normal(n) * 10.0 ** rng.integers(-30, 30, n)
    out = np.concatenate([SPECIAL, bits, scaled, rng.random(n)])
    return out[np.isfinite(out)]


@pytest.mark.parametrize("repr_", [True, False])
@pytest.mark.parametrize("threads", [1, 2, 3])
def test_float_rows_are_pythons_percent_formatting(repr_, threads):
    values = floats(60_000, seed=threads)
    w = 3
    values = values[: len(values) // w * w].reshape(-1, w)
    fmt = "%d" + (" %r" if repr_ else " %.16e") * w + "\n"
    expect = "".join(fmt % (i + 1, *row) for i, row in enumerate(values.tolist()))
    got = _core.float_rows_text(1, values, repr_, threads)
    assert got.dtype == np.uint8 and got.tobytes() == expect.encode()


def test_repr_of_every_bit_pattern_near_the_notation_switches():
    # each float in a few ulps of 1e-4 and 1e16, both signs
    values = []
    for edge in (1e-4, 1e16, 1e-5, 1e15):
        (bits,) = struct.unpack("<q", struct.pack("<d", edge))
        for k in range(-50, 51):
            (v,) = struct.unpack("<d", struct.pack("<q", bits + k))
            values += [v, -v]
    table = np.array(values).reshape(-1, 1)
    expect = "".join(f"{i + 1} {v!r}\n" for i, v in enumerate(values))
    assert _core.float_rows_text(1, table, True, 1).tobytes() == expect.encode()


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_a_value_that_is_not_finite_is_left_to_python(bad):
    table = np.array([[1.0, bad]])
    assert _core.float_rows_text(1, table, True, 1) is None
    assert _core.float_rows_text(1, table, False, 1) is None
    got = b"".join(bytes(c) for c in _text._float_rows(table, repr_=True))
    assert got == f"1 1.0 {float(bad)!r}\n".encode()


@pytest.mark.parametrize("threads", [1, 2, 3])
def test_int_rows_are_pythons_percent_d(threads):
    rng = np.random.default_rng(5)
    table = rng.integers(-(2**63), 2**63 - 1, (200_000, 5))
    table[:10] = [0, -1, 1, 2**63 - 1, -(2**63)]
    seps = [" ", "  ", " 4 ", ""]
    got = _core.int_rows_text(table, seps, threads)
    fmt = "%d %d  %d 4 %d%d\n"
    assert got.tobytes() == "".join(fmt % tuple(r) for r in table.tolist()).encode()
    assert _core.int_rows_text(table[:0], seps, threads).tobytes() == b""
    with pytest.raises(ValueError):
        _core.int_rows_text(table, seps[:2], threads)


@pytest.mark.parametrize("with_nan", [False, True])
def test_msh_output_without_the_core_and_with_a_nan_is_meshios(
    tmp_path, monkeypatch, with_nan
):
    mesh = carved_two_region(150, seed=9)
    quality = np.linspace(-1, 1, mesh.n_tets) ** 3
    if with_nan:
        quality[7] = np.nan  # the core leaves this field to Python
    extra = {
        "quality": quality,
        "axes": np.random.default_rng(1).random((mesh.n_tets, 3)),
    }
    write_mesh(mesh, tmp_path / "core.msh", extra_cell_data=extra)
    with monkeypatch.context() as mp:
        mp.setattr(_text, "_formatter", lambda: None)
        write_mesh(mesh, tmp_path / "python.msh", extra_cell_data=extra)
    with monkeypatch.context() as mp:
        mp.setattr(odt_io, "FAST_IO", False)
        write_mesh(mesh, tmp_path / "meshio.msh", extra_cell_data=extra)
    for name in ("core.msh", "python.msh"):
        assert filecmp.cmp(tmp_path / name, tmp_path / "meshio.msh", shallow=False)

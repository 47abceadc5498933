"""The .vtu writer's account of what it wrote, and the check made of it.

``write_mesh`` renames a fresh ``.vtu`` into place only after
:meth:`odt_cli.fastio.vtu.VtuWritten.check` has found on disk exactly what was
written (instead of reading the whole file back).  Here every kind of damage a
temporary file can take (a truncation, an extra byte, a changed byte in an
array, in a count, in the XML) must make ``write_mesh`` refuse it and leave the
target as it was; and the base64 of the compiled core must be the standard
library's.
"""

from __future__ import annotations

import base64
import binascii
import itertools
import random
from pathlib import Path

import meshio
import numpy as np
import pytest

from odt_cli import fastio
from odt_cli.engine import core
from odt_cli.errors import MeshWriteError
from odt_cli.fastio import _b64
from odt_cli.fastio.vtu import VtuWritten
from odt_cli.io import read_mesh, write_mesh

from .conftest import carved_two_region

_core = core.load()


def std_decode(text: bytes | str) -> bytes | None:
    try:
        return base64.b64decode(text)
    except (binascii.Error, ValueError):
        return None


# -------------------------------------------------------------------- base64
def u8(text: bytes) -> np.ndarray:
    return np.frombuffer(text, np.uint8)


@pytest.mark.parametrize("threads", [1, 2, 3])
def test_encode_and_match_are_the_standard_librarys(threads):
    rng = random.Random(7)
    # sizes around every remainder mod 3, and above the 768 KB a thread takes
    sizes = [*range(12), 3 << 18, (3 << 19) + 1, (3 << 19) + 2, 2_000_003]
    for n in sizes:
        data = np.frombuffer(rng.randbytes(n), np.uint8)
        text = _core.b64encode(data, threads)
        assert text == base64.b64encode(data.tobytes()), n
        out = np.full(len(text) + 5, 33, np.uint8)
        assert _core.b64encode_into(data, out, threads) == len(text)
        assert out[: len(text)].tobytes() == text and (out[len(text) :] == 33).all()
        assert _core.b64_matches(u8(text), data, threads)
        assert not _core.b64_matches(u8(text + b"A"), data, threads)
        if n:
            assert not _core.b64_matches(u8(text[:-1]), data, threads)
            for i in {0, len(text) // 2, len(text) - 1}:
                bad = bytearray(text)
                bad[i] = ord("B") if bad[i] == ord("A") else ord("A")
                same = std_decode(bytes(bad)) == data.tobytes()  # only '=' -> 'A'
                assert _core.b64_matches(u8(bytes(bad)), data, threads) == same
    with pytest.raises(ValueError):
        _core.b64encode_into(data, np.zeros(3, np.uint8), 1)


def test_match_refuses_every_encoding_but_the_padded_one():
    one = np.frombuffer(b"A", np.uint8)
    assert _core.b64_matches(u8(b"QQ=="), one, 1)
    # b64decode gives b"A" for all of these, but they are not what was written
    for text in (b"QR==", b"QQ===", b"Q Q==", b"QQ==\n", b"!QQ=="):
        assert std_decode(text) == b"A"
        assert not _core.b64_matches(u8(text), one, 1), text


@pytest.mark.parametrize("core", [True, False])
def test_pieces_of_text_join_into_the_whole(tmp_path, monkeypatch, core):
    """Arrays are encoded and checked PIECE bytes at a time; any piece size that
    is a multiple of 3 gives the text of the whole."""
    if not core:
        monkeypatch.setattr(_b64, "_core", lambda: None)
    rng = np.random.default_rng(2)
    path = tmp_path / "b64"
    for piece in (3, 30, 3 << 20):
        monkeypatch.setattr(_b64, "PIECE", piece)
        for n in (0, 1, 2, 3, 29, 30, 31, 1000):
            values = rng.random(n)
            with open(path, "wb") as fh:
                written = _b64.write_b64(fh, values)
            text = path.read_bytes()
            assert text == base64.b64encode(values.tobytes()) and written == len(text)
            with open(path, "rb") as fh:
                assert _b64.matches_b64(fh, 0, len(text), values)
                assert not _b64.matches_b64(fh, 0, len(text) - 1, values) or n == 0
                if n:
                    other = values.copy()
                    other[-1] += 1.0
                    assert not _b64.matches_b64(fh, 0, len(text), other)


def test_count_byte_is_bytes_count():
    text = b"a\nb\n\n" * 100_001 + b"x"
    assert _core.count_byte(text, ord("\n")) == text.count(b"\n")
    assert _core.count_byte(b"", 10) == 0


def test_decode_is_b64decode_on_every_short_string_and_random_ones():
    alphabet = "aG=!\n-/+Q"
    for length in range(7):
        for chars in itertools.product(alphabet, repeat=length):
            text = "".join(chars).encode()
            assert _core.b64decode(text) == std_decode(text), text
    rng = random.Random(3)
    for _ in range(20_000):
        text = "".join(rng.choice(alphabet) for _ in range(rng.randrange(40)))
        assert _core.b64decode(text) == std_decode(text), text
        assert _core.b64decode(text.encode()) == std_decode(text), text
    assert _core.b64decode("QQ==é") is None  # b64decode raises on non-ASCII str
    with pytest.raises(ValueError):
        _b64.b64decode("QQ==é")


# --------------------------------------------------------------- the check
REAL_WRITER = fastio.WRITERS["vtu"]


def damaged_writer(damage):
    """The real .vtu writer, then ``damage(path, written)`` on the temp file."""

    def write(path, *args):
        written = REAL_WRITER(path, *args)
        damage(Path(path), written)
        return written

    return write


def flip(path: Path, at: int) -> None:
    data = bytearray(path.read_bytes())
    data[at] = ord("B") if data[at] == ord("A") else ord("A")
    path.write_bytes(bytes(data))


def damages(written_example: VtuWritten):
    points = written_example.payloads[0]
    conn = written_example.payloads[1]
    return {
        "truncated by one byte": lambda p, w: p.write_bytes(p.read_bytes()[:-1]),
        "cut in the points": lambda p, w: p.write_bytes(
            p.read_bytes()[: w.payloads[0].stop - 7]
        ),
        "one byte more": lambda p, w: p.write_bytes(p.read_bytes() + b"\n"),
        "a point changed": lambda p, w: flip(p, (points.split + points.stop) // 2),
        "a tet changed": lambda p, w: flip(p, conn.stop - 9),
        "a byte count changed": lambda p, w: flip(p, conn.start + 2),
        "the point count changed": lambda p, w: p.write_bytes(
            p.read_bytes().replace(b'NumberOfPoints="', b'NumberOfPoints="1', 1)[:-1]
        ),
        "not XML": lambda p, w: p.write_bytes(
            p.read_bytes().replace(b"</Points>", b"</Point>>", 1)
        ),
        "an array renamed": lambda p, w: p.write_bytes(
            p.read_bytes().replace(b'Name="offsets"', b'Name="offsetz"', 1)
        ),
        "empty": lambda p, w: p.write_bytes(b""),
    }


def written_example(tmp_path: Path, mesh) -> VtuWritten:
    out: list[VtuWritten] = []

    def keep(path, written):
        out.append(written)

    mp = pytest.MonkeyPatch()
    with mp.context() as m:
        m.setitem(fastio.WRITERS, "vtu", damaged_writer(keep))
        write_mesh(mesh, tmp_path / "example.vtu")
    return out[0]


def test_a_damaged_temp_file_is_refused_and_the_target_kept(tmp_path, monkeypatch):
    mesh = carved_two_region(150, seed=5)
    example = written_example(tmp_path, mesh)
    assert example.check(tmp_path / "example.vtu") == {"tetra": mesh.n_tets}
    out = tmp_path / "out.vtu"
    for what, damage in damages(example).items():
        out.write_bytes(b"precious")
        monkeypatch.setitem(fastio.WRITERS, "vtu", damaged_writer(damage))
        with pytest.raises(MeshWriteError) as err:
            write_mesh(mesh, out)
        assert "did not read back" in str(err.value), what
        assert out.read_bytes() == b"precious", what
        assert sorted(p.name for p in tmp_path.iterdir()) == ["example.vtu", "out.vtu"]


def test_every_damage_also_fails_the_check_directly(tmp_path):
    mesh = carved_two_region(150, seed=5)
    example = written_example(tmp_path, mesh)
    good = (tmp_path / "example.vtu").read_bytes()
    for what, damage in damages(example).items():
        path = tmp_path / "copy.vtu"
        path.write_bytes(good)
        damage(path, example)
        assert path.read_bytes() != good, what
        with pytest.raises(ValueError):
            example.check(path)


def test_a_checked_file_reads_back_to_the_arrays_written(tmp_path):
    mesh = carved_two_region(150, seed=6)
    quality = {"q": np.linspace(0, 1, mesh.n_tets)}
    path = tmp_path / "m.vtu"
    write_mesh(mesh, path, extra_cell_data=quality)
    ours, theirs = read_mesh(path), meshio.read(path)
    np.testing.assert_array_equal(ours.points, mesh.points)
    np.testing.assert_array_equal(ours.tets, mesh.tets)
    np.testing.assert_array_equal(theirs.points, mesh.points)
    np.testing.assert_array_equal(theirs.cells_dict["tetra"], mesh.tets)
    np.testing.assert_array_equal(theirs.cell_data["q"][0], quality["q"])


def test_without_the_core_the_same_bytes_and_the_same_check(tmp_path, monkeypatch):
    mesh = carved_two_region(150, seed=8)
    write_mesh(mesh, tmp_path / "core.vtu")
    monkeypatch.setattr(_b64, "_core", lambda: None)
    example = written_example(tmp_path, mesh)
    assert (tmp_path / "example.vtu").read_bytes() == (
        tmp_path / "core.vtu"
    ).read_bytes()
    for what, damage in damages(example).items():
        path = tmp_path / "copy.vtu"
        path.write_bytes((tmp_path / "core.vtu").read_bytes())
        damage(path, example)
        with pytest.raises(ValueError):
            example.check(path)
        assert what

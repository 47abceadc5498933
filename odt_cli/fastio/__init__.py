"""Fast readers and writers for the common mesh formats, in numpy and the core.

meshio parses most formats line by line in Python, and importing it costs more than
reading a small mesh.  The readers here parse whole sections at once with
``np.fromstring``/``np.frombuffer`` and give exactly what meshio 5.3.5 gives (the
same blocks, arrays, dtypes and names), so :mod:`odt_cli.io` can use them in its
place.  They follow meshio's own algorithm step by step, and only as far as they
are sure to agree with it: anything else, including anything malformed, raises
:class:`Unsupported` (or any other exception), and the caller falls back to meshio,
whose error handling then speaks.

Readers: Gmsh MSH 2.2 and 4.1 (ASCII and binary), Medit ``.mesh`` (ASCII) and VTK
XML ``.vtu`` (inline ASCII or base64, zlib-compressed or not).  Writers: Gmsh 2.2
ASCII, byte for byte as meshio writes it, and ``.vtu`` with uncompressed inline
base64 arrays (the layout VTK itself writes).  A writer may return an account of
what it wrote with a ``check(path)`` method (``.vtu``: :class:`vtu.VtuWritten`),
which :mod:`odt_cli.io` runs on the file in place of reading it back whole.

One module per format (``gmsh``, ``medit``, ``vtu``: reader and writer) over
``_text`` (the raw mesh, the refusal, the text helpers) and ``_b64`` (base64).
The package imports neither meshio nor anything of ``odt_cli`` but the compiled
core: its number parser (``csrc/parse.cpp``; the 1M-tet cube's ``$Elements``
in 0.08 s, ``np.fromstring`` 0.27 s), its row formatters for Gmsh text
(``csrc/format.cpp``, a tenth of ``%``'s time) and its base64
(``csrc/base64.cpp``); Python and numpy do each where the core is not built, to
the same bytes.  It knows nothing of errors shown to users.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from pathlib import Path

from ._text import RawBlock, RawMesh, Unsupported
from .gmsh import read_gmsh, write_gmsh22
from .medit import read_medit
from .vtu import read_vtu, write_vtu

__all__ = [
    "READERS",
    "WRITERS",
    "RawBlock",
    "RawMesh",
    "Unsupported",
    "read",
    "read_gmsh",
    "read_medit",
    "read_vtu",
    "write_gmsh22",
    "write_vtu",
]


def read(path: str | Path, file_format: str) -> RawMesh:
    """Read ``path`` in meshio reader format ``file_format`` as meshio would.

    Raises
    ------
    Unsupported
        The format, or something in the file, is not handled here.  Other
        exceptions (``ValueError``, ``IndexError``, ...) mean the same.
    """
    reader = READERS.get(file_format)
    if reader is None or (file_format == "medit" and str(path)[-1] == "b"):
        raise Unsupported(f"no fast {file_format} reader")
    buf = Path(path).read_bytes()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy warns on unparsed text: give up
        return reader(buf)


READERS: dict[str, Callable[[bytes], RawMesh]] = {
    "gmsh": read_gmsh,
    "medit": read_medit,
    "vtu": read_vtu,
}


WRITERS: dict[str, Callable[..., object]] = {
    "gmsh22": write_gmsh22,
    "vtu": write_vtu,
}

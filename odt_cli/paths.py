"""Where a command reads and writes: input/output pairs, report paths, atomic files.

Everything here is checked before any work starts, so a usage error is one
``Error:`` line with nothing read, run or written.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path


def pairs_of(
    paths: Sequence[Path], out_dir: Path | None, out_format: str, format_given: bool
) -> tuple[list[tuple[Path, Path]], bool]:
    """Map the positional arguments to (input, output) pairs; whether a batch.

    With ``--out-dir`` every path is an input; without it exactly two mean IN OUT.

    Raises
    ------
    UsageError
    """
    from .errors import UsageError
    from .io import FORMATS

    if out_dir is None:
        if len(paths) != 2:
            raise UsageError(
                f"expected IN OUT, or inputs with --out-dir DIR; got {len(paths)} "
                f"path{'s' if len(paths) != 1 else ''} and no --out-dir"
            )
        if format_given:
            raise UsageError(
                "--format applies to --out-dir batches; for IN OUT the suffix of "
                "OUT picks the format"
            )
        return [(paths[0], paths[1])], False
    suffix = "." + out_format.strip().lstrip(".").lower()
    if suffix not in FORMATS:
        known = ", ".join(s.lstrip(".") for s in sorted(FORMATS))
        raise UsageError(
            f"--format {out_format!r}: not a tetrahedral mesh format; use one of "
            f"{known}"
        )
    if out_dir.exists() and not out_dir.is_dir():
        raise UsageError(f"--out-dir {out_dir}: is a file, not a folder")
    pairs = [(src, out_dir / (src.stem + suffix)) for src in paths]
    seen: dict[str, Path] = {}
    for src, dst in pairs:
        key = os.path.normcase(os.path.abspath(dst))
        if key in seen:
            raise UsageError(
                f"{seen[key]} and {src} would both be written to {dst}; rename one "
                "or run them separately"
            )
        seen[key] = src
    return pairs, True


def check_reports(
    reports: dict[str, str | None],
    pairs: Sequence[tuple[Path, Path]],
    out_dir: Path | None = None,
) -> None:
    """Check the report destinations (``--json`` etc.) before any work.

    A report may go into ``out_dir``, which is created later.

    Raises
    ------
    UsageError, MeshWriteError
    """
    from .errors import UsageError
    from .io import check_folder

    to_stdout = [flag for flag, value in reports.items() if value == "-"]
    if len(to_stdout) > 1:
        raise UsageError(
            f"{' and '.join(to_stdout)} cannot both write to stdout; give one a "
            "file path"
        )
    labels = {"--json": "JSON", "--csv": "CSV", "--plot": "plot"}
    for flag, value in reports.items():
        if not value or value == "-":
            continue
        path = Path(value)
        into_out_dir = out_dir is not None and os.path.abspath(
            path.parent
        ) == os.path.abspath(out_dir)
        if not into_out_dir:
            check_folder(path)
        for src, dst in pairs:
            for role, other in (("input", src), ("output", dst)):
                if same_file(other, path):
                    raise UsageError(
                        f"{path}: is the {role} file; choose another path for the "
                        f"{labels.get(flag, flag)} report"
                    )


def make_folder(folder: Path) -> None:
    """Create ``--out-dir`` (and its parents).

    Raises
    ------
    MeshWriteError
    """
    from .errors import MeshWriteError

    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise MeshWriteError(
            f"--out-dir {folder}: cannot create it ({err.strerror or err})"
        ) from None


def same_file(a: Path, b: Path) -> bool:
    """Whether ``a`` and ``b`` name one file (same path, symlink or hard link)."""
    try:
        if os.path.realpath(a) == os.path.realpath(b):
            return True
        return b.exists() and a.exists() and a.samefile(b)
    except OSError:
        return False


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file (see below)."""
    write_bytes_atomic(path, text.encode())


def write_bytes_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to a temporary file beside ``path``, then rename it.

    A replaced file keeps its mode; an interrupted or failed write leaves the old
    file (or none) and no temporary file.

    Raises
    ------
    MeshWriteError
    """
    import contextlib
    import stat
    import tempfile

    from .errors import MeshWriteError

    folder = path.parent if str(path.parent) else Path(".")
    tmp = None
    try:
        mode = stat.S_IMODE(os.stat(path).st_mode)  # a replaced file keeps its mode
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        mode = 0o666 & ~umask  # what open() would have made
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=folder)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException as err:
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        if isinstance(err, OSError):
            raise MeshWriteError(
                f"{path}: cannot write ({err.strerror or err})"
            ) from None
        raise

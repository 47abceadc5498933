"""What keeping the input's dihedral range costs: ``improve`` free and kept.

    python benchmarks/angles.py MESH [MESH ...]

For each mesh, ``odt improve`` in-process with ``keep_angles=False`` and with the
default (``keep_angles=True``: a run that widens the input's dihedral range is
redone with every move and flip held inside it), 10 cycles: the input's range,
each run's range, worst and mean radius ratio and seconds, and the change of
mean.  The table of docs/method.md ("The dihedral range") comes from it.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from odt_cli.engine.improve import ImproveOptions, improve
from odt_cli.io import read_mesh


def main(argv: list[str] | None = None) -> int:
    """Print one line per mesh: input, free run, kept run."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("meshes", nargs="+", type=Path)
    parser.add_argument("--cycles", type=int, default=10)
    ns = parser.parse_args(argv)
    for path in ns.meshes:
        mesh = read_mesh(path)
        runs = {}
        for keep in (False, True):
            start = time.perf_counter()
            res = improve(mesh, ImproveOptions(cycles=ns.cycles, keep_angles=keep))
            runs[keep] = (res, time.perf_counter() - start)
        before = runs[True][0].before
        cells = [
            f"{path.name:28s} in {before.radius_ratio_min:.4f} "
            f"{before.dihedral_min_deg:6.2f}-{before.dihedral_max_deg:6.2f}"
        ]
        for keep, label in ((False, "free"), (True, "kept")):
            res, seconds = runs[keep]
            a = res.after
            cells.append(
                f"{label} {a.radius_ratio_min:.4f}/{a.radius_ratio_mean:.4f} "
                f"{a.dihedral_min_deg:6.2f}-{a.dihedral_max_deg:6.2f} {seconds:5.1f}s"
            )
        free, kept = runs[False][0].after, runs[True][0].after
        cells.append(f"mean {kept.radius_ratio_mean - free.radius_ratio_mean:+.4f}")
        print(" | ".join(cells), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

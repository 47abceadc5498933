"""Start-up and `odt stats` speed, as whole cold processes.

    python benchmarks/cli_speed.py [MESH ...] [--repeat 5]

Times ``odt --help`` and ``odt stats MESH`` (default: the ~57k-tet
``benchmarks/meshes/cube.msh``, made by ``make_meshes.py``) as whole processes,
best and median of ``--repeat`` runs, beside ``python -c pass`` for the
interpreter's own start-up.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def timed(cmd: list[str], repeat: int) -> tuple[float, float]:
    """Best and median wall seconds of ``cmd`` over ``repeat`` runs."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        subprocess.run(
            cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        times.append(time.perf_counter() - start)
    return min(times), statistics.median(times)


def main(argv: list[str] | None = None) -> int:
    """Print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("meshes", nargs="*", type=Path)
    parser.add_argument("--repeat", type=int, default=5)
    ns = parser.parse_args(argv)
    meshes = ns.meshes or [HERE / "meshes" / "cube.msh"]
    odt = [sys.executable, "-m", "odt_cli"]
    rows = [
        ("python -c pass", [sys.executable, "-c", "pass"]),
        ("odt --help", [*odt, "--help"]),
    ]
    rows += [(f"odt stats {m.name}", [*odt, "stats", str(m)]) for m in meshes]
    rows += [
        (f"odt stats {m.name} --json", [*odt, "stats", str(m), "--json"])
        for m in meshes
    ]
    print(f"{'command':<40} {'best s':>8} {'median s':>9}")
    for label, cmd in rows:
        best, median = timed(cmd, ns.repeat)
        print(f"{label:<40} {best:>8.3f} {median:>9.3f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

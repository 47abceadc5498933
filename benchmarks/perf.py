"""Speed and memory: ``odt improve --cycles 10`` beside Gmsh's and MMG's optimisers.

    python benchmarks/perf.py [MESH ...] [--repeat 3] [--stat median|best]
                              [--peers gmsh,mmg] [--markdown FILE]

With no MESH it takes ``benchmarks/meshes/cube.msh`` (~57k tets), ``cube_200k.msh``,
``cube_445k.msh`` and ``cube_1m.msh`` (make them with
``python benchmarks/make_meshes.py --sizes medium,large``).  Every run is a whole
process (start-up, read, optimise, write) of odt as installed (its Python sources
byte-compiled first, as ``pip install .`` does) timed from spawn to exit, with its peak
resident memory from ``wait4``; runs alternate between tools and repeat (3 times
by default), and the table shows the median time of each tool (``--stat best``: the
best), the ratios of odt's time to each peer's (measured in the same run of this
script), time per tet per cycle and the largest peak memory per tet over the
runs, and the quality each tool reached.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import peers  # noqa: E402

DEFAULT = ["cube.msh", "cube_200k.msh", "cube_445k.msh", "cube_1m.msh"]


def main(argv: list[str] | None = None) -> int:
    """Alternate odt and the peers on each mesh and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("meshes", nargs="*", type=Path)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--stat", choices=("median", "best"), default="median")
    parser.add_argument("--cycles", type=int, default=10)
    parser.add_argument("--peers", default="gmsh,mmg")
    parser.add_argument("--markdown", type=Path)
    parser.add_argument(
        "--busy",
        action="store_true",
        help="keep one core busy with a spinning process while timing (the "
        "'other core busy' comparison)",
    )
    ns = parser.parse_args(argv)
    spinner = None
    if ns.busy:
        import subprocess

        spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        return _run(ns)
    finally:
        if spinner is not None:
            spinner.kill()
            spinner.wait()


def _byte_compile() -> None:
    """Compile odt's Python sources to bytecode, as ``pip install .`` does.

    A source checkout run with ``PYTHONDONTWRITEBYTECODE`` set (as on the shared
    machines) would otherwise compile every module on every start: about 0.1 s
    of each odt process that an installed odt does not pay.
    """
    import compileall
    import importlib.util

    spec = importlib.util.find_spec("odt_cli")
    if spec is not None and spec.origin is not None:
        compileall.compile_dir(str(Path(spec.origin).parent), quiet=1)


def _run(ns: argparse.Namespace) -> int:
    _byte_compile()
    meshes = ns.meshes or [
        HERE / "meshes" / n for n in DEFAULT if (HERE / "meshes" / n).exists()
    ]
    peer_names = [p for p in ns.peers.split(",") if p]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for path in meshes:
            ref = peers.read_tet_mesh(path)
            n_tets = len(ref.tets)
            runs: dict[str, list[dict[str, Any]]] = {}
            for _ in range(ns.repeat):
                for tool in ["odt", *peer_names]:
                    if tool == "odt":
                        out = Path(tmp) / "odt.vtu"
                        res = peers.run_odt_process(
                            ["--cycles", str(ns.cycles)], path, out
                        )
                        if "error" in res:
                            raise RuntimeError(f"odt failed: {res['error']}")
                        wall, rss = res["wall_seconds"], res["peak_rss_mb"]
                        stages = res["report"].get("stages") or {}
                    else:
                        out = Path(tmp) / f"{tool}{peers.DEFAULT_SUFFIX[tool]}"
                        proc = peers.run_peer_process(tool, path, out)
                        if proc.returncode != 0:
                            continue
                        wall, rss = proc.wall_seconds, proc.peak_rss_mb
                        stages = {}
                    got = peers.read_tet_mesh(out)
                    runs.setdefault(tool, []).append(
                        {
                            "wall": wall,
                            "rss_mb": rss,
                            "stages": stages,
                            **peers.quality_summary(got.points, got.tets),
                        }
                    )
            row = {
                "mesh": path.name,
                "tets": n_tets,
                **{t: summary(r, ns.stat) for t, r in runs.items()},
            }
            rows.append(row)
            _print(row, peer_names, ns.cycles)
    if ns.markdown:
        ns.markdown.write_text(markdown(rows, peer_names, ns.cycles))
    return 0


def summary(runs: list[dict[str, Any]], stat: str) -> dict[str, Any]:
    """One tool's runs on one mesh: the run of median (or best) wall time, with
    the largest peak memory of all of them and every wall time."""
    by_time = sorted(runs, key=lambda r: r["wall"])
    pick = by_time[0] if stat == "best" else by_time[(len(by_time) - 1) // 2]
    return {
        **pick,
        "rss_mb": max(r["rss_mb"] for r in runs),
        "walls": [r["wall"] for r in runs],
    }


def _line(row: dict[str, Any], peer_names: list[str], cycles: int) -> list[str]:
    o = row["odt"]
    cells = [
        row["mesh"],
        f"{row['tets']:,}",
        f"{o['wall']:.2f}",
        f"{1e6 * o['wall'] / (row['tets'] * cycles):.2f}",
        f"{1024 * o['rss_mb'] / row['tets']:.2f}",
        f"{o['rho_min']:.3f}/{o['rho_mean']:.3f}",
        _stages(o.get("stages") or {}, o["wall"]),
    ]
    for p in peer_names:
        if p in row:
            q = row[p]
            cells += [
                f"{q['wall']:.2f}",
                f"{o['wall'] / q['wall']:.2f}",
                f"{q['rho_min']:.3f}/{q['rho_mean']:.3f}",
            ]
        else:
            cells += ["-", "-", "-"]
    return cells


def _stages(stages: dict[str, float], wall: float) -> str:
    """odt's seconds per stage (its --json ``stages``), and the rest of the
    process's wall time (start-up, imports, exit) last."""
    keys = ("read", "cycles", "quality_phase", "write")
    parts = [f"{stages.get(k, 0.0):.2f}" for k in keys]
    rest = wall - sum(stages.values())
    return "/".join([*parts, f"{rest:.2f}"])


def _header(peer_names: list[str]) -> list[str]:
    h = ["mesh", "tets", "odt s", "odt us/tet/cycle", "odt KB/tet", "odt rho min/mean"]
    h += ["odt stages s (read/cycles/quality/write/start-up)"]
    for p in peer_names:
        h += [f"{p} s", f"odt/{p}", f"{p} rho min/mean"]
    return h


def _print(row: dict[str, Any], peer_names: list[str], cycles: int) -> None:
    print(" | ".join(_header(peer_names)))
    print(" | ".join(_line(row, peer_names, cycles)), flush=True)


def markdown(rows: list[dict[str, Any]], peer_names: list[str], cycles: int) -> str:
    """The table as markdown."""
    h = _header(peer_names)
    out = ["| " + " | ".join(h) + " |", "|" + "---|" * len(h)]
    out += ["| " + " | ".join(_line(r, peer_names, cycles)) + " |" for r in rows]
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())

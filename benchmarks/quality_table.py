"""Quality table: the input, the paper's method (both fallbacks), odt's default, peers.

    python benchmarks/quality_table.py [MESH ...] [--peers gmsh,mmg] [--markdown FILE]

With no MESH it takes every volume mesh of ``../shared/meshes`` (when present),
the shipped samples and the Gmsh-style meshes of ``benchmarks/meshes`` (make them
with ``make_meshes.py``).  Every run is a whole ``odt improve`` process (or a peer
process, see ``peers.py``) timed from spawn to exit, and every output is measured
by ``peers.quality_summary`` (independent of odt's own code), with a check that
the boundary and material interfaces are unchanged.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import peers  # noqa: E402

ROOT = HERE.parent
SHARED = ROOT.parent / "shared" / "meshes"
VOLUME_SUFFIXES = (".msh", ".mesh", ".vtk", ".vtu")

RUNS: dict[str, list[str]] = {
    "paper-reject": ["--no-quality-phase", "--fallback", "reject"],
    "paper": ["--no-quality-phase"],
    "odt": [],
    "odt-slide": ["--boundary", "slide"],
    # curved surfaces too, within 5 % of the mean boundary edge (see run_args)
    "odt-curved": ["--boundary", "slide"],
}
CURVED_FRACTION = 0.05


def run_args(name: str, ref: Any) -> list[str]:
    """The ``odt improve`` flags of a run on mesh ``ref`` (``peers.read_tet_mesh``).

    ``odt-curved`` adds ``--slide-tolerance`` at ``CURVED_FRACTION`` of the mean
    edge of the input's boundary faces, so the table means the same on any scale.
    """
    args = list(RUNS[name])
    if name == "odt-curved":
        faces, _ = peers.surface_faces(ref)
        p = ref.points
        edge = np.linalg.norm(p[faces[:, 0]] - p[faces[:, 1]], axis=1).mean()
        args += ["--slide-tolerance", f"{CURVED_FRACTION * edge:.6g}"]
    return args


def default_inputs() -> list[Path]:
    """Shared volume meshes, samples and generated Gmsh-style meshes."""
    found: list[Path] = []
    for folder in (SHARED, SHARED / "extras", ROOT / "sample_meshes", HERE / "meshes"):
        if folder.is_dir():
            for path in sorted(folder.iterdir()):
                if (
                    path.suffix in VOLUME_SUFFIXES
                    and "_200k" not in path.name
                    and "_445k" not in path.name
                    and "_1m" not in path.name
                ):
                    found.append(path)
    return found


def main(argv: list[str] | None = None) -> int:
    """Run every configuration on every mesh and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("meshes", nargs="*", type=Path)
    parser.add_argument(
        "--peers",
        default="gmsh,mmg,mmg-noinsert,tetgen,cgal",
        help="comma list, '' for none (mmg-noinsert: MMG keeping the vertex count;"
        " tetgen, cgal: skipped where the tetgen program, or g++ and CGAL's"
        " headers, are not installed)",
    )
    parser.add_argument(
        "--runs",
        default="paper-reject,paper,odt",
        help=f"comma list of {sorted(RUNS)}, '' for none",
    )
    parser.add_argument("--markdown", type=Path, help="also write the table here")
    parser.add_argument("--json", type=Path, help="write all rows as JSON here")
    ns = parser.parse_args(argv)
    inputs = ns.meshes or default_inputs()
    peer_names = [p for p in ns.peers.split(",") if p]
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        out_dir = Path(tmp)
        for in_path in inputs:
            ref = peers.read_tet_mesh(in_path)
            raw = {
                "mesh": in_path.name,
                "run": "input",
                **peers.quality_summary(ref.points, ref.tets),
            }
            rows.append(raw)
            _print(raw, header=len(rows) == 1)
            for name in [r for r in ns.runs.split(",") if r]:
                out = out_dir / f"{in_path.stem}.{name}.vtu"
                res = peers.run_odt_process(
                    ["--cycles", "10", *run_args(name, ref)], in_path, out
                )
                row: dict[str, Any] = {"mesh": in_path.name, "run": name}
                if "error" in res:
                    row["error"] = res["error"]
                else:
                    got = peers.read_tet_mesh(out)
                    row.update(peers.quality_summary(got.points, got.tets))
                    row.update(peers.surface_check(ref, got))
                    row["wall_seconds"] = res["wall_seconds"]
                    row["peak_rss_mb"] = res["peak_rss_mb"]
                    row["points_same"] = len(got.points) == len(ref.points)
                    first = res["report"]["cycles"][:1]
                    row["illegal_1"] = first[0]["illegal"] if first else 0
                rows.append(row)
                _print(row)
            for peer in peer_names:
                if peer == "tetgen" and peers.tetgen_executable() is None:
                    continue
                if peer == "cgal" and peers.cgal_executable() is None:
                    continue
                out = out_dir / f"{in_path.stem}.{peer}{peers.DEFAULT_SUFFIX[peer]}"
                proc = peers.run_peer_process(peer, in_path, out)
                row = {
                    "mesh": in_path.name,
                    "run": peer,
                    "wall_seconds": proc.wall_seconds,
                    "peak_rss_mb": proc.peak_rss_mb,
                }
                if proc.returncode != 0 or proc.run is None:
                    row["error"] = f"exit {proc.returncode}"
                else:
                    got = peers.read_tet_mesh(out)
                    row.update(peers.quality_summary(got.points, got.tets))
                    row.update(peers.surface_check(ref, got))
                    row["points_same"] = len(got.points) == len(ref.points)
                rows.append(row)
                _print(row)
    if ns.markdown:
        ns.markdown.write_text(markdown(rows))
    if ns.json:
        ns.json.write_text(json.dumps(rows, indent=1, default=str))
    return 0


COLUMNS = [
    ("mesh", "mesh", "{}"),
    ("run", "run", "{}"),
    ("tets", "tets", "{:,}"),
    ("rho_min", "min rho", "{:.4f}"),
    ("rho_mean", "mean rho", "{:.4f}"),
    ("rho_below", "rho<0.01", "{}"),
    ("dihedral_min", "min dih", "{:.1f}"),
    ("dihedral_max", "max dih", "{:.1f}"),
    ("wall_seconds", "seconds", "{:.2f}"),
    ("boundary_same", "boundary kept", "{}"),
    ("points_same", "vertices kept", "{}"),
]


def _cell(row: dict[str, Any], key: str, fmt: str) -> str:
    value = row.get(key)
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "NO"
    return fmt.format(value)


def _print(row: dict[str, Any], header: bool = False) -> None:
    if header:
        print(" | ".join(h for _, h, _ in COLUMNS))
    print(
        " | ".join(_cell(row, k, f) for k, _, f in COLUMNS)
        + (f"  ! {row['error']}" if "error" in row else ""),
        flush=True,
    )


def markdown(rows: list[dict[str, Any]]) -> str:
    """The rows as a markdown table."""
    lines = [
        "| " + " | ".join(h for _, h, _ in COLUMNS) + " |",
        "|" + "---|" * len(COLUMNS),
    ]
    for row in rows:
        lines.append("| " + " | ".join(_cell(row, k, f) for k, _, f in COLUMNS) + " |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())

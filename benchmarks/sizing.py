#!/usr/bin/env python
"""Sizing benchmark: does an optimiser keep a graded mesh's element sizes?

    python benchmarks/sizing.py [--small] [--cycles N] [--runs LIST] [--drift]
                                [--out-dir DIR] [--markdown] [--json FILE]

It makes the graded meshes of ``graded.py`` (size ratios 8-10 around a point, a
plane, an axis and a segment; Gmsh's optimisers off), runs every optimiser on
each as a whole process (``odt improve`` with ``--sizing input`` and
``--sizing uniform``, MMG3D ``-optim -nosurf`` with and without ``-noinsert``,
Gmsh's optimiser; see ``peers.py``) and measures the outputs here, in numpy,
independently of odt's engine:

* **size ratio per distance bin**: interior vertices (on no boundary face) are
  counted in bins of their distance to the feature, before (``n_b``) and after
  (``n_a``); a bin's volume is fixed, so ``(n_b / n_a) ** (1/3)`` is the
  element size after / before there (1 = kept, > 1 coarser after).  The bin
  edges come from the input: the fine zone ``[0, r0]`` and log-spaced shells to
  the farthest vertex, neighbours merged until each bin has ``--min-count``
  vertices.  "worst" is the bin farthest from 1;
* **fine kept**: the share of the input's interior fine-zone vertices still in
  the fine zone after, by vertex index where the tool kept the numbering (the
  same count and every boundary vertex at its index: odt does; marked ``i``),
  else the count ratio ``n_a / n_b`` of the fine zone (marked ``c``);
* min / mean radius ratio, dihedral range, tets, vertices, whole-process
  seconds (wall, and CPU: the wall time grows on a shared machine), and
  whether the boundary vertices are the same set of positions.

Until odt has ``--sizing`` (it exits 2 with "No such option"), odt runs without
it, labelled "odt (no --sizing yet)"; the script uses the option as soon as the
CLI accepts it.  ``--drift`` also runs odt at 10 and 100 cycles and prints the
per-bin difference (issue 13 asks for at most 0.02).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import peers  # noqa: E402
from feature import Feature  # noqa: E402

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
FEATURE_KINDS = ("point", "plane", "axis", "segment")


# ---------------------------------------------------------------------------
# Measures (numpy only; the tests call them on synthetic data)
# ---------------------------------------------------------------------------


def feature_distances(points: FloatArray, feature: Feature) -> FloatArray:
    """``(n,) float64`` distances of ``(n, 3)`` points to the feature (to a
    plane unsigned, to an axis as to an infinite line)."""
    rel = np.asarray(points, dtype=np.float64) - np.asarray(feature.origin)
    vec = np.asarray(feature.direction, dtype=np.float64)
    if feature.kind == "point":
        return np.linalg.norm(rel, axis=1)
    if feature.kind == "plane":
        return np.abs(rel @ (vec / np.linalg.norm(vec)))
    if feature.kind == "axis":
        unit = vec / np.linalg.norm(vec)
        return np.linalg.norm(rel - np.outer(rel @ unit, unit), axis=1)
    if feature.kind == "segment":
        t = np.clip(rel @ vec / (vec @ vec), 0.0, 1.0)
        return np.linalg.norm(rel - np.outer(t, vec), axis=1)
    raise ValueError(f"feature kind {feature.kind!r}; expected one of {FEATURE_KINDS}")


def boundary_vertex_mask(n_points: int, tets: NDArray[np.integer]) -> BoolArray:
    """``(n_points,) bool``: on a face of exactly one tetrahedron."""
    mesh = peers.TetMesh(np.zeros((n_points, 3)), tets, np.zeros(len(tets), np.int32))
    faces, _ = peers.surface_faces(mesh)
    mask = np.zeros(n_points, dtype=bool)
    mask[faces.ravel()] = True
    return mask


def interior_mask(n_points: int, tets: NDArray[np.integer]) -> BoolArray:
    """Vertices used by a tetrahedron and on no boundary face."""
    used = np.zeros(n_points, dtype=bool)
    used[np.asarray(tets).ravel()] = True
    return used & ~boundary_vertex_mask(n_points, tets)


def distance_bin_edges(
    distances: FloatArray, fine_radius: float, *, n_bins: int = 7, min_count: int = 200
) -> FloatArray:
    """Bin edges for the size ratios, from the input's interior distances.

    The first bin is the fine zone ``[0, fine_radius]``; ``n_bins - 1``
    log-spaced shells reach the farthest vertex (the sizes grow with the
    distance, so each shell holds a similar range of sizes).  Then the bin
    with the fewest vertices is merged with its smaller neighbour until every
    bin has at least ``min_count`` (or one bin is left).

    Returns ``(k + 1,) float64`` increasing edges: bin ``j`` holds
    ``edges[j] < d <= edges[j + 1]`` (the first includes 0); the last edge is
    a hair above the largest distance.
    """
    far = float(np.max(distances)) * (1.0 + 1e-9)
    if fine_radius >= far or n_bins < 2:
        edges = [0.0, far]
    else:
        edges = [0.0, *np.geomspace(fine_radius, far, n_bins)]
    edges_arr = np.asarray(edges, dtype=np.float64)
    while len(edges_arr) > 2:
        counts = bin_counts(distances, edges_arr)
        j = int(np.argmin(counts))
        if counts[j] >= min_count:
            break
        if j == 0:
            drop = 1
        elif j == len(counts) - 1:
            drop = j
        else:  # merge with the smaller neighbour: drop the edge between them
            drop = j if counts[j - 1] <= counts[j + 1] else j + 1
        edges_arr = np.delete(edges_arr, drop)
    return edges_arr


def bin_counts(distances: FloatArray, edges: FloatArray) -> NDArray[np.int64]:
    """Number of distances per bin ``(edges[j], edges[j + 1]]``; the first bin
    includes 0 and values past the last edge are not counted."""
    idx = np.searchsorted(edges, distances, side="left") - 1
    idx[distances == edges[0]] = 0
    ok = (idx >= 0) & (idx < len(edges) - 1)
    return np.bincount(idx[ok], minlength=len(edges) - 1).astype(np.int64)


def size_ratios(before: NDArray[np.integer], after: NDArray[np.integer]) -> FloatArray:
    """Size after / before per bin, ``(n_before / n_after) ** (1/3)``.

    The bins' volumes do not change, so the vertex density ratio gives the
    element size ratio; ``inf`` where a bin lost every vertex.
    """
    b = np.asarray(before, dtype=np.float64)
    a = np.asarray(after, dtype=np.float64)
    with np.errstate(divide="ignore"):
        return np.cbrt(b / a)


def worst_bin(ratios: FloatArray) -> int:
    """Index of the ratio farthest from 1 (the first one on a tie)."""
    return int(np.argmax(np.abs(np.asarray(ratios) - 1.0)))


def keeps_numbering(
    ref_points: FloatArray, ref_boundary: BoolArray, out_points: FloatArray
) -> bool:
    """Whether the output has the input's vertex count and every boundary
    vertex at its own index (to a 1e-12 relative round trip): then vertex ``i``
    of the output is vertex ``i`` of the input moved."""
    if len(ref_points) != len(out_points):
        return False
    scale = float(np.ptp(ref_points, axis=0).max()) or 1.0
    gap = np.abs(ref_points[ref_boundary] - out_points[ref_boundary])
    return bool(np.all(gap <= 1e-12 * scale))


def fine_share_kept(
    before_distances: FloatArray,
    before_interior: BoolArray,
    after_distances: FloatArray,
    after_interior: BoolArray,
    fine_radius: float,
    *,
    by_index: bool,
) -> float:
    """Share of the input's interior fine-zone vertices (``d <= fine_radius``)
    still in the fine zone after.

    ``by_index`` when output vertex ``i`` is input vertex ``i``
    (:func:`keeps_numbering`): the share of those vertices still interior and
    inside.  Otherwise the count ratio ``n_after / n_before`` of interior
    fine-zone vertices (it may exceed 1).  ``nan`` without any such vertex.
    """
    fine_before = before_interior & (before_distances <= fine_radius)
    n_before = int(np.count_nonzero(fine_before))
    if n_before == 0:
        return float("nan")
    if by_index:
        inside = after_distances[fine_before] <= fine_radius
        stay = after_interior[fine_before] & inside
        return float(np.count_nonzero(stay)) / n_before
    n_after = np.count_nonzero(after_interior & (after_distances <= fine_radius))
    return float(n_after) / n_before


def boundary_kept(
    ref_points: FloatArray,
    ref_boundary: BoolArray,
    out_points: FloatArray,
    out_boundary: BoolArray,
) -> bool:
    """Whether the boundary vertices are the same set of positions (rounded to
    1e-10 of the input's extent, so a text round trip does not count)."""
    scale = float(np.ptp(ref_points, axis=0).max()) or 1.0

    def as_set(points: FloatArray) -> set[tuple[float, ...]]:
        return set(map(tuple, np.round(points / scale, 10).tolist()))

    return as_set(ref_points[ref_boundary]) == as_set(out_points[out_boundary])


def mean_edge_length_per_bin(
    points: FloatArray, tets: NDArray[np.integer], feature: Feature, edges: FloatArray
) -> FloatArray:
    """Mean length of the mesh edges whose midpoint falls in each distance bin
    (``nan`` for a bin without one): the grading the input really has."""
    tets = np.asarray(tets)
    pairs = np.stack([tets[:, [0, 0, 0, 1, 1, 2]], tets[:, [1, 2, 3, 2, 3, 3]]], -1)
    ends = np.unique(np.sort(pairs.reshape(-1, 2), axis=1), axis=0)
    a, b = points[ends[:, 0]], points[ends[:, 1]]
    lengths = np.linalg.norm(a - b, axis=1)
    mids = feature_distances(0.5 * (a + b), feature)
    idx = np.clip(np.searchsorted(edges, mids, side="left") - 1, 0, len(edges) - 2)
    sums = np.bincount(idx, weights=lengths, minlength=len(edges) - 1)
    counts = np.bincount(idx, minlength=len(edges) - 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return sums / counts


# ---------------------------------------------------------------------------
# Runs
# ---------------------------------------------------------------------------

RUN_NAMES = ("odt-input", "odt-uniform", "mmg", "mmg-noinsert", "gmsh")
LABELS = {
    "odt-input": "odt input",
    "odt-uniform": "odt uniform",
    "odt-none": "odt (no --sizing yet)",
    "mmg": "mmg",
    "mmg-noinsert": "mmg -noinsert",
    "gmsh": "gmsh",
}
LABEL_WIDTH = 26  # the longest label and " x100"


def sizing_unsupported(error: str) -> bool:
    """Whether an ``odt improve`` failure is click rejecting ``--sizing``
    (exit 2, "No such option"), as ``peers.run_odt_process`` reports it."""
    return error.startswith("exit 2") and "no such option" in error.lower()


class OdtRunner:
    """Whole ``odt improve`` processes with ``--sizing`` while the CLI has it.

    ``has_sizing`` is ``None`` until the first run tells; after a run that
    click rejected for ``--sizing`` it is ``False`` and odt runs without it.
    """

    def __init__(self) -> None:
        self.has_sizing: bool | None = None

    def run(
        self, in_path: Path, out_path: Path, *, cycles: int, sizing: str
    ) -> tuple[str, dict[str, Any]]:
        """Run odt; return the run's key (``odt-SIZING`` or ``odt-none``) and
        ``peers.run_odt_process``'s result."""
        base = ["--cycles", str(cycles)]
        if self.has_sizing is not False:
            res = peers.run_odt_process([*base, "--sizing", sizing], in_path, out_path)
            if not sizing_unsupported(res.get("error", "")):
                self.has_sizing = True
                return f"odt-{sizing}", res
            self.has_sizing = False
        return "odt-none", peers.run_odt_process(base, in_path, out_path)


@dataclass
class Reference:
    """The input of a case, measured once."""

    name: str
    feature: Feature
    fine_radius: float
    mesh: peers.TetMesh
    boundary: BoolArray
    interior: BoolArray
    distances: FloatArray
    edges: FloatArray
    counts: NDArray[np.int64]
    edge_lengths: FloatArray


def reference(
    mesh: peers.TetMesh,
    feature: Feature,
    fine_radius: float,
    *,
    name: str = "mesh",
    min_count: int = 200,
) -> Reference:
    """Measure an input mesh once: its interior, distances, bins and grading."""
    n = len(mesh.points)
    interior = interior_mask(n, mesh.tets)
    dist = feature_distances(mesh.points, feature)
    edges = distance_bin_edges(dist[interior], fine_radius, min_count=min_count)
    return Reference(
        name,
        feature,
        fine_radius,
        mesh,
        boundary_vertex_mask(n, mesh.tets),
        interior,
        dist,
        edges,
        bin_counts(dist[interior], edges),
        mean_edge_length_per_bin(mesh.points, mesh.tets, feature, edges),
    )


def measure(ref: Reference, out: peers.TetMesh) -> dict[str, Any]:
    """Every figure of one output against its input."""
    n = len(out.points)
    interior = interior_mask(n, out.tets)
    dist = feature_distances(out.points, ref.feature)
    ratios = size_ratios(ref.counts, bin_counts(dist[interior], ref.edges))
    by_index = keeps_numbering(ref.mesh.points, ref.boundary, out.points)
    share = fine_share_kept(
        ref.distances, ref.interior, dist, interior, ref.fine_radius, by_index=by_index
    )
    row = peers.quality_summary(out.points, out.tets)
    row.update(
        ratios=ratios.tolist(),
        worst=worst_bin(ratios),
        fine_kept=share,
        fine_by="i" if by_index else "c",
        vertices=n,
        vertices_kept=n == len(ref.mesh.points),
        boundary_kept=boundary_kept(
            ref.mesh.points, ref.boundary, out.points, boundary_vertex_mask(n, out.tets)
        ),
    )
    return row


def run_one(
    run: str, ref: Reference, in_path: Path, out_dir: Path, odt: OdtRunner, cycles: int
) -> dict[str, Any]:
    """One optimiser on one input, measured; ``error`` says why not."""
    row: dict[str, Any] = {"mesh": ref.name, "cycles": cycles}
    if run.startswith("odt-"):
        out = out_dir / f"{ref.name}.{run}.{cycles}.vtu"
        key, res = odt.run(in_path, out, cycles=cycles, sizing=run[4:])
        row["run"] = key
        if "error" in res:
            return {**row, "error": res["error"]}
        row["seconds"], row["cpu_seconds"] = res["wall_seconds"], res["cpu_seconds"]
        report = res.get("report", {})
        row["stop_reason"] = report.get("stop_reason")
        row["rolled_back"] = len(report.get("rolled_back", []))
    else:
        out = out_dir / f"{ref.name}.{run}{peers.DEFAULT_SUFFIX[run]}"
        proc = peers.run_peer_process(run, in_path, out)
        row["run"] = run
        if proc.returncode != 0 or proc.run is None:
            tail = " | ".join(proc.log.strip().splitlines()[-2:])
            return {**row, "error": f"exit {proc.returncode}: {tail}"}
        row["seconds"], row["cpu_seconds"] = proc.wall_seconds, proc.cpu_seconds
    row.update(measure(ref, peers.read_tet_mesh(out)))
    return row


# ---------------------------------------------------------------------------
# Tables
# ---------------------------------------------------------------------------


def _fmt(value: float, spec: str = ".2f") -> str:
    return "-" if value is None or not np.isfinite(value) else format(value, spec)


def _worst(row: dict[str, Any]) -> str:
    j = row["worst"]
    return f"{_fmt(row['ratios'][j])} (bin {j + 1})"


def _fine(row: dict[str, Any]) -> str:
    return f"{_fmt(100 * row['fine_kept'], '.0f')} % {row['fine_by']}"


def _rho(row: dict[str, Any]) -> str:
    return f"{row['rho_min']:.3f} / {row['rho_mean']:.3f}"


def _dihedral(row: dict[str, Any]) -> str:
    return f"{row['dihedral_min']:.1f}-{row['dihedral_max']:.1f}"


def print_reference(ref: Reference, seconds: float) -> None:
    """The input's counts, bins and grading."""
    mesh = ref.mesh
    print(
        f"\n{ref.name}: {len(mesh.tets):,} tets, {len(mesh.points):,} vertices "
        f"({int(ref.interior.sum()):,} interior), meshed in {seconds:.1f} s; "
        f"feature {ref.feature.kind}, fine zone d <= {ref.fine_radius:g}"
    )
    print("  bin           " + "".join(f"{j + 1:>8}" for j in range(len(ref.counts))))
    print("  d <=          " + "".join(f"{e:>8.3g}" for e in ref.edges[1:]))
    print("  interior n    " + "".join(f"{c:>8}" for c in ref.counts))
    print("  mean edge     " + "".join(f"{h:>8.4f}" for h in ref.edge_lengths))
    grading = ref.edge_lengths[-1] / ref.edge_lengths[0]
    print(f"  grading (far / fine mean edge): {grading:.1f}")
    q = peers.quality_summary(mesh.points, mesh.tets)
    print(
        f"  input: rho {q['rho_min']:.4f} / {q['rho_mean']:.4f}, dihedral "
        f"{q['dihedral_min']:.1f}-{q['dihedral_max']:.1f}"
    )
    print(
        f"  {'run':<{LABEL_WIDTH}} {'tets':>7} {'verts':>7} {'worst bin':>14} "
        f"{'fine kept':>10} {'rho min / mean':>15} {'dihedral':>11} {'bnd':>4} "
        f"{'wall s':>6} {'cpu s':>6}"
    )


def print_row(row: dict[str, Any]) -> None:
    """One run: the summary line and its per-bin ratios."""
    label = LABELS[row["run"]] + ("" if row["cycles"] == 10 else f" x{row['cycles']}")
    if "error" in row:
        print(f"  {label:<{LABEL_WIDTH}} ! {row['error']}", flush=True)
        return
    print(
        f"  {label:<{LABEL_WIDTH}} {row['tets']:>7} {row['vertices']:>7} "
        f"{_worst(row):>14} {_fine(row):>10} {_rho(row):>15} {_dihedral(row):>11} "
        f"{'yes' if row['boundary_kept'] else 'NO':>4} {row['seconds']:>6.2f} "
        f"{row['cpu_seconds']:>6.2f}"
    )
    ratios = " ".join(_fmt(r) for r in row["ratios"])
    stop = row.get("stop_reason")
    if stop is not None and (stop != "cycles" or row["rolled_back"]):
        ratios += f"   (odt: stop {stop}, {row['rolled_back']} cycles rolled back)"
    print("  " + " " * LABEL_WIDTH + " per bin " + ratios)


def markdown(
    refs: list[Reference], rows: list[dict[str, Any]], drift: list[dict[str, Any]]
) -> str:
    """The summary table, the per-bin table and (with ``--drift``) the drift
    table, as Markdown of at most about 100 columns."""
    done = [r for r in rows if "error" not in r]
    lines = [
        "| mesh | run | worst bin | fine kept | min / mean rho | dihedral | s (cpu) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in done:
        lines.append(
            f"| {r['mesh']} | {LABELS[r['run']]} | {_worst(r)} | {_fine(r)} | "
            f"{_rho(r)} | {_dihedral(r)} | "
            f"{r['seconds']:.1f} ({r['cpu_seconds']:.1f}) |"
        )
    lines.append("")
    lines.append(
        "Fine kept: `i` by vertex index, `c` by counts (the tool renumbers or "
        "adds vertices). Seconds: wall time of the whole process (CPU time)."
    )
    width = max(len(ref.counts) for ref in refs)
    head = "| mesh | run | " + " | ".join(f"bin {j + 1}" for j in range(width)) + " |"
    lines += ["", head, "|---|---|" + "---|" * width]
    for ref in refs:
        pad = [""] * (width - len(ref.counts))
        cells = [f"{e:.3g}" for e in ref.edges[1:]] + pad
        lines.append(f"| {ref.name} | *d <=* | " + " | ".join(cells) + " |")
        for r in done:
            if r["mesh"] == ref.name:
                cells = [_fmt(x) for x in r["ratios"]] + pad
                lines.append(f"| | {LABELS[r['run']]} | " + " | ".join(cells) + " |")
    if drift:
        lines += [
            "",
            "| mesh | size ratio, 100 - 10 cycles, per bin | max abs | fine kept |",
            "|---|---|---|---|",
        ]
        for d in drift:
            diff = " ".join(f"{x:+.2f}" for x in d["diff"])
            kept = f"{100 * d['fine_10']:.0f} % -> {100 * d['fine_100']:.0f} %"
            lines.append(f"| {d['mesh']} | {diff} | {d['max_abs']:.3f} | {kept} |")
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------
# Driver
# ---------------------------------------------------------------------------


def _drift(
    ref: Reference, in_path: Path, out_dir: Path, odt: OdtRunner, at_10: Any
) -> dict[str, Any] | None:
    """odt's default run at 100 cycles against the one at 10, bin by bin."""
    if at_10 is None or "error" in at_10:
        at_10 = run_one("odt-input", ref, in_path, out_dir, odt, 10)
        print_row(at_10)
    at_100 = run_one("odt-input", ref, in_path, out_dir, odt, 100)
    print_row(at_100)
    if "error" in at_10 or "error" in at_100:
        return None
    diff = np.asarray(at_100["ratios"]) - np.asarray(at_10["ratios"])
    print("  " + " " * LABEL_WIDTH + " 100-10  " + " ".join(f"{x:+.2f}" for x in diff))
    return {
        "mesh": ref.name,
        "run": at_100["run"],
        "diff": diff.tolist(),
        "max_abs": float(np.max(np.abs(diff))),
        "fine_10": at_10["fine_kept"],
        "fine_100": at_100["fine_kept"],
        "seconds_100": at_100["seconds"],
        "cpu_seconds_100": at_100["cpu_seconds"],
    }


def main(argv: list[str] | None = None) -> int:
    """Make the graded meshes, run every optimiser, print the tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=10, help="odt's cycles")
    parser.add_argument(
        "--runs",
        default=",".join(RUN_NAMES),
        help=f"comma list of {', '.join(RUN_NAMES)} (default all)",
    )
    parser.add_argument("--cases", default="", help="comma list (default all)")
    parser.add_argument("--small", action="store_true", help="~5x fewer tets, quick")
    parser.add_argument(
        "--drift", action="store_true", help="also odt at 10 and 100 cycles"
    )
    parser.add_argument("--min-count", type=int, default=None, help="per bin")
    parser.add_argument("--out-dir", type=Path, help="keep meshes here")
    parser.add_argument("--markdown", action="store_true", help="print Markdown too")
    parser.add_argument("--json", type=Path, help="write every row as JSON here")
    ns = parser.parse_args(argv)
    runs = [r for r in ns.runs.split(",") if r]
    unknown = sorted(set(runs) - set(RUN_NAMES))
    if unknown:
        parser.error(f"unknown runs {', '.join(unknown)}; choose from {RUN_NAMES}")
    if ns.out_dir is not None:
        ns.out_dir.mkdir(parents=True, exist_ok=True)
        return _bench(ns, runs, ns.out_dir)
    with tempfile.TemporaryDirectory(prefix="odt-sizing-") as tmp:
        return _bench(ns, runs, Path(tmp))


def _bench(ns: argparse.Namespace, runs: list[str], out_dir: Path) -> int:
    import graded  # imports gmsh

    names = [c for c in ns.cases.split(",") if c]
    cases = [c for c in graded.CASES if not names or c.name in names]
    if not cases:
        known = ", ".join(c.name for c in graded.CASES)
        raise SystemExit(f"no case among {names}; the cases are {known}")
    min_count = ns.min_count or (60 if ns.small else 200)
    scale = graded.SMALL_SCALE if ns.small else 1.0
    odt = OdtRunner()
    refs: list[Reference] = []
    rows: list[dict[str, Any]] = []
    drift: list[dict[str, Any]] = []
    for case in cases:
        stats = graded.make(case, out_dir, scale=scale)
        mesh = peers.read_tet_mesh(stats.path)
        ref = reference(
            mesh, case.feature, case.fine_radius, name=case.name, min_count=min_count
        )
        refs.append(ref)
        print_reference(ref, stats.seconds)
        at_10 = None
        for run in runs:
            if run == "odt-uniform" and odt.has_sizing is False and "odt-input" in runs:
                continue  # the same run as odt-input without the option
            row = run_one(run, ref, stats.path, out_dir, odt, ns.cycles)
            rows.append(row)
            print_row(row)
            if run == "odt-input" and ns.cycles == 10:
                at_10 = row
        if ns.drift:
            found = _drift(ref, stats.path, out_dir, odt, at_10)
            if found is not None:
                drift.append(found)
    if odt.has_sizing is False:
        print("\nodt has no --sizing option yet: it ran with the engine's default.")
    if ns.markdown:
        print("\n" + markdown(refs, rows, drift))
    if ns.json:
        bins = [
            {"mesh": r.name, "edges": r.edges.tolist(), "counts": r.counts.tolist()}
            for r in refs
        ]
        data = {"rows": rows, "drift": drift, "bins": bins}
        ns.json.write_text(json.dumps(data, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

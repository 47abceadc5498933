"""Reports: quality summaries as JSON dicts and as rich tables.

The JSON shape is the stable interface batch users parse: keys may be added in a
later ``schema`` but none removed or renamed.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .engine.quality import HISTOGRAM_EDGES, QualitySummary

if TYPE_CHECKING:
    from rich.console import Console

SCHEMA = 1


def stats_dict(summary: QualitySummary, file: str | None = None) -> dict[str, Any]:
    """Return the ``odt stats --json`` object of one mesh."""
    out: dict[str, Any] = {"schema": SCHEMA}
    if file is not None:
        out["file"] = file
    out.update(
        {
            "points": summary.points,
            "tets": summary.tets,
            "boundary_faces": summary.boundary_faces,
            "volume": summary.volume,
            "inverted": summary.inverted,
            "zero_volume": summary.zero_volume,
            "radius_ratio": {
                "min": summary.radius_ratio_min,
                "mean": summary.radius_ratio_mean,
                "max": summary.radius_ratio_max,
            },
            "below": {"threshold": summary.threshold, "count": summary.below},
            "dihedral_deg": {
                "min": summary.dihedral_min_deg,
                "max": summary.dihedral_max_deg,
            },
            "mean_ratio": {
                "min": summary.mean_ratio_min,
                "mean": summary.mean_ratio_mean,
            },
            "odt_energy": summary.odt_energy,
            "regions": summary.regions,
            "interface_faces": summary.interface_faces,
            "embedded_faces": summary.embedded_faces,
            "free_vertices": summary.free_vertices,
            "histogram": {
                "radius_ratio_edges": [float(e) for e in HISTOGRAM_EDGES],
                "counts": list(summary.histogram),
            },
        }
    )
    return out


def render_stats(
    rows: Sequence[tuple[str, QualitySummary]], console: Console, *, histogram: bool
) -> None:
    """Print one table row per mesh and, if asked, each one's rho histogram."""
    from rich.table import Table

    thr = rows[0][1].threshold if rows else 0.01
    table = Table(title="Mesh quality (radius ratio = 3 r_in / R_circ)")
    table.add_column("file", overflow="fold")
    for col in ("points", "tets", "inverted", "min", "mean", f"< {thr:g}", "dihedral"):
        table.add_column(col, justify="right")
    for name, s in rows:
        table.add_row(
            _esc(Path(name).name),
            f"{s.points:,}",
            f"{s.tets:,}",
            f"{s.inverted:,}",
            f"{s.radius_ratio_min:.3g}",
            f"{s.radius_ratio_mean:.3f}",
            f"{s.below:,}",
            f"{s.dihedral_min_deg:.1f}-{s.dihedral_max_deg:.1f}",
        )
    console.print(table)
    if histogram:
        for name, s in rows:
            render_histogram(name, s, console)


def render_histogram(name: str, s: QualitySummary, console: Console) -> None:
    """Print a small horizontal bar chart of the radius-ratio histogram."""
    width = 40
    top = max(max(s.histogram), 1)
    console.print(f"radius ratio histogram: {_esc(name)}", highlight=False)
    for i, count in enumerate(s.histogram):
        lo, hi = HISTOGRAM_EDGES[i], HISTOGRAM_EDGES[i + 1]
        bar = "#" * (round(width * count / top) if count else 0)
        if count and not bar:
            bar = "."
        console.print(f"  {lo:.1f}-{hi:.1f} {bar:<{width}} {count:,}", highlight=False)


def render_improve(
    before: QualitySummary,
    after: QualitySummary,
    cycles: int,
    console: Console,
    *,
    extra: Mapping[str, str] | None = None,
) -> None:
    """Print the paper's Table 1 for one run: initial mesh vs after N cycles."""
    from rich.table import Table

    table = Table(title="Quality (radius ratio), as in the paper's Table 1")
    table.add_column("mesh")
    table.add_column("min rho", justify="right")
    table.add_column("mean rho", justify="right")
    table.add_column(f"tets < {before.threshold:g}", justify="right")
    table.add_column("min dihedral", justify="right")
    table.add_column("max dihedral", justify="right")
    table.add_column("tets", justify="right")
    for label, s in (("initial", before), (f"after {cycles} cycles", after)):
        table.add_row(
            label,
            f"{s.radius_ratio_min:.4g}",
            f"{s.radius_ratio_mean:.4f}",
            f"{s.below:,}",
            f"{s.dihedral_min_deg:.2f}",
            f"{s.dihedral_max_deg:.2f}",
            f"{s.tets:,}",
        )
    console.print(table)
    for key, value in (extra or {}).items():
        console.print(f"{key}: {_esc(value)}", highlight=False)


def _esc(text: str) -> str:
    from rich.markup import escape

    return escape(text)


def improve_dict(result: Any, input_file: str, output_file: str) -> dict[str, Any]:
    """Return the ``odt improve --json`` object of one run."""
    return {
        "schema": SCHEMA,
        "input": stats_dict(result.before, input_file),
        "output": stats_dict(result.after, output_file),
        "seconds": result.seconds,
        "stop_reason": result.stop_reason,
        "rolled_back": list(result.rolled_back),
        "bad": result.bad.as_dict() if result.bad is not None else None,
        "cycles": [record.as_dict() for record in result.history],
    }

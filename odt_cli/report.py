"""Reports: quality summaries as JSON dicts and as rich tables.

The JSON shape is the stable interface batch users parse; :mod:`odt_cli.schema`
describes it.  Tables fit the console's width (80 columns when it is not a
terminal): columns are dropped and file names shortened in the middle, never
wrapped.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from .engine.quality import (
    HISTOGRAM_EDGES,
    QualitySummary,
)

if TYPE_CHECKING:
    from rich.console import Console

from .schema import SCHEMA

# Histogram edges in the JSON report: rounded, so 0.3 reads as 0.3.
EDGE_DIGITS = 10

FloatArray = npt.NDArray[np.float64]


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
            "edge_length": {
                "min": summary.edge_length_min,
                "median": summary.edge_length_median,
                "max": summary.edge_length_max,
            },
            "size_spread": summary.size_spread,
            "histogram": {
                "radius_ratio_edges": [
                    round(float(e), EDGE_DIGITS) for e in HISTOGRAM_EDGES
                ],
                "counts": list(summary.histogram),
            },
        }
    )
    return out


def render_stats(
    rows: Sequence[tuple[str, QualitySummary]], console: Console, *, histogram: bool
) -> None:
    """Print one table row per mesh and, if asked, each one's rho histogram."""
    thr = rows[0][1].threshold if rows else 0.01
    summaries = [s for _, s in rows]
    any_inverted = any(s.inverted for s in summaries)
    columns = [
        _Column("points", [f"{s.points:,}" for s in summaries], drop=2),
        _Column("tets", [f"{s.tets:,}" for s in summaries]),
        _Column(
            "inverted",
            [f"{s.inverted:,}" for s in summaries],
            drop=0 if any_inverted else 3,
        ),
        _Column("min", [f"{s.radius_ratio_min:.3g}" for s in summaries]),
        _Column("mean", [f"{s.radius_ratio_mean:.3f}" for s in summaries]),
        _Column(f"< {thr:g}", [f"{s.below:,}" for s in summaries]),
        _Column(
            "dihedral",
            [f"{s.dihedral_min_deg:.1f}-{s.dihedral_max_deg:.1f}" for s in summaries],
            drop=1,
        ),
    ]
    console.print(
        _fitted_table(
            "Mesh quality (radius ratio = 3 r_in / R_circ)",
            "file",
            [Path(name).name for name, _ in rows],
            columns,
            console.width,
        )
    )
    if histogram:
        for name, s in rows:
            render_histogram(name, s, console)


@dataclass(frozen=True)
class _Column:
    """A right-aligned table column; ``drop`` > 0: may be dropped to fit (the
    highest first)."""

    header: str
    cells: list[Any]  # str, or rich Text for styled cells
    drop: int = 0

    @property
    def width(self) -> int:
        return max([len(self.header), *(len(str(c)) for c in self.cells)])


# File names are shortened to no fewer characters than this (or their own
# length) before columns are dropped.
NAME_MIN = 24


def _fitted_table(
    title: str,
    name_header: str,
    names: Sequence[str],
    columns: Sequence[_Column],
    width: int,
) -> Any:
    """A table of ``names`` and ``columns`` at most ``width`` characters wide.

    Droppable columns go first, then names are shortened in the middle; no cell
    ever wraps.
    """
    from rich.table import Table

    cols = list(columns)
    need = max([len(name_header), *(len(n) for n in names)])

    def room(cs: Sequence[_Column]) -> int:  # for names: borders and padding off
        return width - sum(c.width for c in cs) - 3 * (len(cs) + 1) - 1

    while room(cols) < min(need, NAME_MIN) and any(c.drop for c in cols):
        cols.remove(max(cols, key=lambda c: c.drop))
    name_width = max(len(name_header), min(need, room(cols)))
    table = Table(title=title)
    table.add_column(name_header, no_wrap=True, overflow="ellipsis")
    for c in cols:
        table.add_column(c.header, justify="right", no_wrap=True, overflow="ellipsis")
    for i, name in enumerate(names):
        table.add_row(_esc(shorten(name, name_width)), *(c.cells[i] for c in cols))
    return table


def shorten(name: str, width: int) -> str:
    """``name`` in at most ``width`` characters, cut in the middle: its start and
    its end (the suffix, and the number that tells files apart) stay."""
    if len(name) <= width:
        return name
    if width <= 3:
        return name[:width]
    tail = (width - 3 + 1) // 2
    return name[: width - 3 - tail] + "..." + name[len(name) - tail :]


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
    """Print the paper's Table 1 for one run: initial mesh vs after N cycles.

    The closing lines (``extra``) name the same ``--threshold`` as the table.
    """
    both = (before, after)
    columns = [
        _Column("tets", [f"{s.tets:,}" for s in both], drop=1),
        _Column("min rho", [f"{s.radius_ratio_min:.4g}" for s in both]),
        _Column("mean rho", [f"{s.radius_ratio_mean:.4f}" for s in both]),
        _Column(f"< {before.threshold:g}", [f"{s.below:,}" for s in both]),
        _Column(
            "dihedral (deg)",
            [f"{s.dihedral_min_deg:.2f}-{s.dihedral_max_deg:.2f}" for s in both],
        ),
    ]
    console.print(
        _fitted_table(
            "Quality (radius ratio), as in the paper's Table 1",
            "mesh",
            ["initial", f"after {cycles} cycles"],
            columns,
            console.width,
        )
    )
    # in the order given (tasks.run_notes puts the sizes' line last)
    for key, value in (extra or {}).items():
        console.print(f"{key}: {_esc(value)}", highlight=False, soft_wrap=True)


def _esc(text: str) -> str:
    from rich.markup import escape

    return escape(text)


def size_line(size: Any) -> str:
    """The Table-1 print's line for the sizes (``ImproveResult.size``)."""
    if size is None:
        return ""
    kept = {"input": "the input's", "field": "the size field's"}.get(
        size.sizing, "the input's (not kept: --sizing uniform)"
    )
    return (
        f"{kept} sizes, h_after/h_target median {size.ratio_median:.3f} "
        f"(5-95 %: {size.ratio_p5:.3f}-{size.ratio_p95:.3f}), "
        f"{100 * size.moved_share:.1f} % of vertices changed size by > "
        f"{100 * size.moved_above:.0f} %"
    )


def stats_line(summary: QualitySummary, file: str) -> dict[str, Any]:
    """Return the ``odt stats --json`` line of one mesh (see :mod:`schema`)."""
    return {"schema": SCHEMA, "command": "stats", **_stats_object(summary, file)}


def _stats_object(summary: QualitySummary, file: str) -> dict[str, Any]:
    """A stats object: :func:`stats_dict` without ``schema``."""
    out = stats_dict(summary, file)
    del out["schema"]
    return out


def error_dict(
    command: str, file: str, output_file: str | None, error: str
) -> dict[str, Any]:
    """Return the ``--json`` line of an input that failed."""
    line: dict[str, Any] = {"schema": SCHEMA, "command": command, "file": file}
    if command != "stats":
        line["output_file"] = output_file
    line["error"] = error
    return line


def improve_dict(
    result: Any,
    input_file: str,
    output_file: str,
    *,
    surface: Mapping[str, Any] | None = None,
    stages: Mapping[str, float] | None = None,
    threads: int = 0,
) -> dict[str, Any]:
    """Return the ``odt improve --json`` object of one run (see :mod:`schema`)."""
    out: dict[str, Any] = {
        "schema": SCHEMA,
        "command": "improve",
        "file": input_file,
        "output_file": output_file,
        "input": _stats_object(result.before, input_file),
        "output": _stats_object(result.after, output_file),
        "seconds": result.seconds,
        "stages": dict(stages or {}),
        "threads": threads,
        "stop_reason": result.stop_reason,
        "rolled_back": list(result.rolled_back),
        "bad": result.bad.as_dict() if result.bad is not None else None,
        "boundary_shift": result.boundary_shift,
        "size": result.size.as_dict() if result.size is not None else None,
        "notes": dict(result.notes),
        "cycles": [record.as_dict() for record in result.history],
    }
    if surface is not None:
        out["surface"] = dict(surface)
    return out


# ------------------------------------------------------------------ pipelines
# Columns of the --csv tables.
IMPROVE_CSV_FIELDS = (
    "file",
    "output",
    "mesh",
    "cycles",
    "tets",
    "min_rho",
    "mean_rho",
    "threshold",
    "below",
    "min_dihedral_deg",
    "max_dihedral_deg",
    "seconds",
    "error",
)
STATS_CSV_FIELDS = (
    "file",
    "points",
    "tets",
    "inverted",
    "min_rho",
    "mean_rho",
    "max_rho",
    "threshold",
    "below",
    "min_dihedral_deg",
    "max_dihedral_deg",
    "error",
)


def improve_csv_rows(report: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The two Table-1 rows (initial, after N cycles) of an improve report."""
    rows = []
    cycles = len(report["cycles"])
    for label, key in (("initial", "input"), (f"after {cycles} cycles", "output")):
        s = report[key]
        rows.append(
            {
                "file": report["input"].get("file", ""),
                "output": report["output"].get("file", ""),
                "mesh": label,
                "cycles": 0 if key == "input" else cycles,
                "tets": s["tets"],
                "min_rho": s["radius_ratio"]["min"],
                "mean_rho": s["radius_ratio"]["mean"],
                "threshold": s["below"]["threshold"],
                "below": s["below"]["count"],
                "min_dihedral_deg": s["dihedral_deg"]["min"],
                "max_dihedral_deg": s["dihedral_deg"]["max"],
                "seconds": report["seconds"] if key == "output" else "",
                "error": "",
            }
        )
    return rows


def stats_csv_row(stats: Mapping[str, Any]) -> dict[str, Any]:
    """The ``odt stats --csv`` row of one ``stats_dict``."""
    return {
        "file": stats.get("file", ""),
        "points": stats["points"],
        "tets": stats["tets"],
        "inverted": stats["inverted"],
        "min_rho": stats["radius_ratio"]["min"],
        "mean_rho": stats["radius_ratio"]["mean"],
        "max_rho": stats["radius_ratio"]["max"],
        "threshold": stats["below"]["threshold"],
        "below": stats["below"]["count"],
        "min_dihedral_deg": stats["dihedral_deg"]["min"],
        "max_dihedral_deg": stats["dihedral_deg"]["max"],
        "error": "",
    }


def csv_text(fields: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> str:
    """Rows as CSV text with a header; missing fields are empty."""
    import csv
    import io

    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(fields), lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow(csv_row_values(fields, row))
    return buf.getvalue()


def csv_row_values(fields: Sequence[str], row: Mapping[str, Any]) -> dict[str, Any]:
    """``row`` restricted to ``fields`` as CSV cells (floats in full, or empty)."""
    return {k: _csv_value(row.get(k, "")) for k in fields}


def _csv_value(value: Any) -> Any:
    return repr(value) if isinstance(value, float) else value


def generate_dict(
    surface: Mapping[str, Any],
    summary: QualitySummary,
    input_file: str,
    output_file: str,
    *,
    stages: Mapping[str, float] | None = None,
    threads: int = 0,
) -> dict[str, Any]:
    """Return the ``odt generate --json`` object of one surface (see :mod:`schema`).

    ``surface`` holds the counts of :meth:`SurfaceSummary.as_dict` plus
    ``edge_length`` and ``seconds``, as in ``odt improve``'s ``surface``.
    """
    return {
        "schema": SCHEMA,
        "command": "generate",
        "file": input_file,
        "output_file": output_file,
        "surface": dict(surface),
        "output": _stats_object(summary, output_file),
        "stages": dict(stages or {}),
        "threads": threads,
    }


def render_batch(rows: Sequence[Mapping[str, Any]], console: Console) -> None:
    """Print the end-of-batch table: one row per input, failures included.

    Each row maps ``file``, ``error`` and, for a success, ``tets``, ``min_in``,
    ``min_out``, ``mean_in``, ``mean_out`` and ``seconds`` (strings; ``*_in``
    absent when there is no "before").
    """
    from rich.text import Text

    failed = sum(1 for row in rows if row.get("error"))
    title = f"{len(rows)} inputs, {len(rows) - failed} written"
    if failed:
        title += f", {failed} failed (errors above)"

    def change(row: Mapping[str, Any], key: str) -> str:
        out = row.get(f"{key}_out", "")
        return f"{row[key + '_in']}->{out}" if f"{key}_in" in row else out

    columns = [
        _Column("tets", [row.get("tets", "") for row in rows], drop=2),
        _Column("min rho", [change(row, "min") for row in rows]),
        _Column("mean rho", [change(row, "mean") for row in rows]),
        _Column("seconds", [row.get("seconds", "") for row in rows], drop=3),
        _Column(
            "status",
            [
                Text("failed", style="red") if row.get("error") else Text("ok", "green")
                for row in rows
            ],
        ),
    ]
    names = [Path(row["file"]).name for row in rows]
    console.print(_fitted_table(title, "file", names, columns, console.width))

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

from .engine.cut import CUT_BAD_RHO, quality_cut
from .engine.quality import (
    HISTOGRAM_EDGES,
    QualitySummary,
    dihedral_angles,
    radius_ratios,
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
# Bins of the --plot histograms: radius ratio in [0, 1], dihedral angles in degrees.
PLOT_RHO_EDGES = np.linspace(0.0, 1.0, 51)
PLOT_DIHEDRAL_EDGES_DEG = np.linspace(0.0, 180.0, 91)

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


def quality_histograms(tet_points: FloatArray) -> dict[str, list[int]]:
    """Counts of radius ratios and of all six dihedral angles, on the plot bins.

    Parameters
    ----------
    tet_points : (m, 4, 3) float64

    Returns
    -------
    dict
        ``{"rho": counts over PLOT_RHO_EDGES, "dihedral_deg": counts over
        PLOT_DIHEDRAL_EDGES_DEG}``, as plain lists (they travel between processes
        and into JSON).
    """
    rho = np.clip(radius_ratios(tet_points), 0.0, 1.0)
    dih = np.degrees(dihedral_angles(tet_points)).reshape(-1)
    return {
        "rho": np.histogram(rho, bins=PLOT_RHO_EDGES)[0].tolist(),
        "dihedral_deg": np.histogram(dih, bins=PLOT_DIHEDRAL_EDGES_DEG)[0].tolist(),
    }


def add_histograms(
    total: dict[str, list[int]] | None, more: dict[str, list[int]]
) -> dict[str, list[int]]:
    """Return the bin-wise sum of two :func:`quality_histograms` results."""
    if total is None:
        return {k: list(v) for k, v in more.items()}
    return {k: [a + b for a, b in zip(total[k], more[k], strict=True)] for k in total}


# --plot formats, by suffix: what matplotlib writes without LaTeX or plugins.
PLOT_FORMATS = ("png", "jpg", "jpeg", "pdf", "svg", "eps", "ps", "tif", "tiff", "webp")


def plot_format(path: Path) -> str:
    """The image format ``--plot path`` asks for, by its suffix.

    Raises
    ------
    UsageError
        matplotlib is missing, or cannot write that suffix.
    """
    from .errors import UsageError

    try:
        import matplotlib  # noqa: F401, TID251 - the package itself first
        from matplotlib.backend_bases import FigureCanvasBase  # noqa: TID251
    except ImportError:
        raise UsageError(
            "--plot needs matplotlib, which is not installed; install it with "
            "pip install matplotlib (or pip install '.[plot]' in odt's source folder)"
        ) from None
    known = [f for f in PLOT_FORMATS if f in FigureCanvasBase.get_supported_filetypes()]
    suffix = path.suffix.lower().lstrip(".")
    if suffix not in known:
        what = f"'.{suffix}' files" if suffix else "a file without a suffix"
        raise UsageError(
            f"--plot {path}: cannot draw {what}; use one of {', '.join(known)}"
        )
    return suffix


def plot_data(mesh: Any, out: Any = None, *, label: str = "mesh") -> dict[str, Any]:
    """What ``--plot`` draws of one run, computed where the meshes are.

    Parameters
    ----------
    mesh : TetMesh
        The input (or the only mesh: ``odt stats``, ``odt generate``).
    out : TetMesh, optional
        The improved mesh, cut by the same plane as ``mesh``.
    label : str
        The cut's title when there is no ``out``.

    Returns
    -------
    dict
        ``before`` (and ``after``): :func:`quality_histograms`; ``cuts``: a list
        of (label, :func:`quality_cut`) pairs for :func:`quality_plot`.
    """
    cut = quality_cut(mesh.points, mesh.tets)
    data: dict[str, Any] = {"before": quality_histograms(mesh.points[mesh.tets])}
    if out is None:
        data["cuts"] = [(label, cut)]
        return data
    plane = {"axis": cut["axis"], "offset": cut["offset"]}
    data["after"] = quality_histograms(out.points[out.tets])
    data["cuts"] = [
        ("before", cut),
        ("after", quality_cut(out.points, out.tets, **plane)),
    ]
    return data


def quality_plot(
    before: Mapping[str, Sequence[int]],
    after: Mapping[str, Sequence[int]] | None,
    title: str,
    *,
    cuts: Sequence[tuple[str, Mapping[str, Any]]] = (),
    file_format: str = "png",
) -> bytes:
    """Draw the rho and dihedral histograms, before and after, and mesh cuts.

    Parameters
    ----------
    before, after : mapping
        :func:`quality_histograms` results (``after`` may be ``None``).
    title : str
    cuts : sequence of (label, :func:`quality_cut` result)
        Drawn side by side under the histograms, on one colour scale.
    file_format : str
        One of ``PLOT_FORMATS`` (see :func:`plot_format`).

    Returns
    -------
    bytes
        The file's content.  Uses matplotlib's Agg backend (no display needed);
        import errors propagate so the caller can say how to install it.
    """
    import io

    # Figure() needs no pyplot and no display: the Agg canvas is implied
    from matplotlib.figure import Figure  # noqa: TID251 - the one module that may

    rows = 2 if cuts else 1
    fig = Figure(figsize=(10, 4 * rows + (0.5 if cuts else 0)), layout="constrained")
    grid = fig.add_gridspec(rows, max(len(cuts), 2), height_ratios=[1, 1.3][:rows])
    ax_rho = fig.add_subplot(grid[0, 0])
    ax_dih = fig.add_subplot(grid[0, -1])
    _draw_histograms(ax_rho, ax_dih, before, after)
    if cuts:
        mappable = None
        axes = [fig.add_subplot(grid[1, i]) for i in range(len(cuts))]
        for ax, (label, cut) in zip(axes, cuts, strict=True):
            mappable = _draw_cut(ax, label, cut)
        fig.colorbar(mappable, ax=axes, label="radius ratio of the cut tets")  # type: ignore[arg-type]
    fig.suptitle(title)
    buf = io.BytesIO()
    fig.savefig(buf, format=file_format, dpi=100, **_reproducible(file_format))
    return buf.getvalue()


def _draw_histograms(
    ax_rho: Any,
    ax_dih: Any,
    before: Mapping[str, Sequence[int]],
    after: Mapping[str, Sequence[int]] | None,
) -> None:
    series = [("before" if after is not None else "tets", before, "#999999")]
    if after is not None:
        series.append(("after", after, "#1f77b4"))
    for label, hist, color in series:
        for ax, key, edges in (
            (ax_rho, "rho", PLOT_RHO_EDGES),
            (ax_dih, "dihedral_deg", PLOT_DIHEDRAL_EDGES_DEG),
        ):
            counts = np.asarray(hist[key], dtype=float)
            ax.stairs(
                counts,
                edges,
                label=label,
                color=color,
                fill=color == "#999999",
                alpha=0.5 if color == "#999999" else 1.0,
                linewidth=1.5,
            )
    ax_rho.set_xlabel("radius ratio 3 r_in / R_circ (1 = regular)")
    ax_rho.set_ylabel("tets")
    ax_rho.set_yscale("symlog", linthresh=10)
    ax_dih.set_xlabel("dihedral angle (degrees; 70.5 = regular)")
    ax_dih.set_ylabel("angles")
    ax_dih.set_yscale("symlog", linthresh=10)
    ax_dih.axvline(np.degrees(np.arccos(1 / 3)), color="k", linewidth=0.5)
    ax_rho.legend(loc="upper left")


def _draw_cut(ax: Any, label: str, cut: Mapping[str, Any]) -> Any:
    """Draw one :func:`quality_cut`; return the collection (for the colour bar)."""
    from matplotlib.collections import PolyCollection  # noqa: TID251

    triangles = np.asarray(cut["triangles"], dtype=np.float64)
    rho = np.asarray(cut["rho"], dtype=np.float64)
    # worst on top: a sliver's thin section is not hidden under its neighbours
    order = np.argsort(-rho, kind="stable")
    polys = PolyCollection(
        triangles[order],  # type: ignore[arg-type]  # an (k, 3, 2) array is a sequence
        array=rho[order],
        cmap="RdYlGn",
        edgecolors=(0.2, 0.2, 0.2, 0.35),
        linewidths=0.15,
    )
    polys.set_clim(0.0, 1.0)
    ax.add_collection(polys)
    names = "xyz"
    u, v = cut["uv_axes"]
    if len(triangles):
        flat = triangles.reshape(-1, 2)
        ax.set_xlim(flat[:, 0].min(), flat[:, 0].max())
        ax.set_ylim(flat[:, 1].min(), flat[:, 1].max())
    ax.set_aspect("equal")
    ax.set_xlabel(names[u])
    ax.set_ylabel(names[v])
    ax.set_title(
        f"{label}: cut {names[cut['axis']]} = {cut['offset']:.4g}, "
        f"{cut['tets']:,} tets, {cut['below']:,} below {CUT_BAD_RHO:g}",
        fontsize=9,
    )
    return polys


def _reproducible(file_format: str) -> dict[str, Any]:
    """savefig arguments that leave out dates and versions where the format has
    them, so the same mesh draws the same file."""
    if file_format == "png":
        return {"metadata": {"Software": None}}
    if file_format == "pdf":
        return {"metadata": {"Creator": None, "Producer": None, "CreationDate": None}}
    if file_format == "svg":
        return {"metadata": {"Creator": None, "Date": None}}
    return {}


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

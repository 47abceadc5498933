"""Reports: quality summaries as JSON dicts and as rich tables.

The JSON shape is the stable interface batch users parse: keys may be added in a
later ``schema`` but none removed or renamed.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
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

SCHEMA = 2  # 2: improve reports gained boundary_shift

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
    size = (extra or {}).get("sizes")
    for key, value in (extra or {}).items():
        if key != "sizes":
            console.print(f"{key}: {_esc(value)}", highlight=False)
    if size:
        console.print(f"sizes: {_esc(size)}", highlight=False)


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
        "boundary_shift": result.boundary_shift,
        "size": result.size.as_dict() if result.size is not None else None,
        "cycles": [record.as_dict() for record in result.history],
    }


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


# --plot writes the format its suffix names; matplotlib's name of each
PLOT_FORMATS = {
    ".png": "png",
    ".jpg": "jpeg",
    ".jpeg": "jpeg",
    ".pdf": "pdf",
    ".svg": "svg",
}


def plot_format(path: str | Path) -> str:
    """The matplotlib format of a ``--plot`` file, from its suffix.

    Raises
    ------
    UsageError
        Any other suffix (one line naming the valid ones).
    """
    from .errors import UsageError

    suffix = Path(path).suffix.lower()
    if suffix not in PLOT_FORMATS:
        raise UsageError(
            f"{path}: cannot draw a plot as {suffix or 'a file without a suffix'!r}; "
            f"name it .png, .jpg, .pdf or .svg"
        )
    return PLOT_FORMATS[suffix]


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
    file_format : {"png", "jpeg", "pdf", "svg"}
        See :func:`plot_format`.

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
        fig.colorbar(mappable, ax=axes, label="radius ratio of the cut tets")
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
        triangles[order],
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
        writer.writerow({k: _csv_value(row.get(k, "")) for k in fields})
    return buf.getvalue()


def _csv_value(value: Any) -> Any:
    return repr(value) if isinstance(value, float) else value


def generate_dict(
    surface: Mapping[str, Any],
    summary: QualitySummary,
    input_file: str,
    output_file: str,
    *,
    edge_length: float,
    seconds: float,
) -> dict[str, Any]:
    """Return the ``odt generate --json`` object of one surface."""
    return {
        "schema": SCHEMA,
        "surface": {"file": input_file, **surface},
        "output": stats_dict(summary, output_file),
        "edge_length": edge_length,
        "seconds": seconds,
    }


def render_batch(rows: Sequence[Mapping[str, Any]], console: Console) -> None:
    """Print the end-of-batch table: one row per input, failures included.

    Each row maps ``file``, ``error`` and, for a success, ``tets``, ``min_in``,
    ``min_out``, ``mean_in``, ``mean_out`` and ``seconds`` (strings; ``*_in``
    absent when there is no "before").
    """
    from rich.table import Table

    failed = sum(1 for row in rows if row.get("error"))
    title = f"{len(rows)} inputs, {len(rows) - failed} written"
    if failed:
        title += f", {failed} failed (errors above)"
    table = Table(title=title)
    table.add_column("file", overflow="fold")
    for col in ("tets", "min rho", "mean rho", "seconds"):
        table.add_column(col, justify="right", no_wrap=True)
    table.add_column("status", no_wrap=True)
    for row in rows:
        cells = []
        for key in ("min", "mean"):
            out = row.get(f"{key}_out", "")
            cells.append(f"{row[key + '_in']} -> {out}" if f"{key}_in" in row else out)
        table.add_row(
            _esc(Path(row["file"]).name),
            row.get("tets", ""),
            *cells,
            row.get("seconds", ""),
            "[red]failed[/red]" if row.get("error") else "[green]ok[/green]",
        )
    console.print(table)

"""The ``--plot`` pictures: radius-ratio and dihedral-angle histograms before and
after, and a cut through the mesh coloured by radius ratio (matplotlib, the
``plot`` extra; imported only when a plot is asked for).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from .engine.cut import CUT_BAD_RHO, quality_cut
from .engine.quality import dihedral_angles, radius_ratios

FloatArray = npt.NDArray[np.float64]

# Bins of the --plot histograms: radius ratio in [0, 1], dihedral angles in degrees.
PLOT_RHO_EDGES = np.linspace(0.0, 1.0, 51)
PLOT_DIHEDRAL_EDGES_DEG = np.linspace(0.0, 180.0, 91)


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

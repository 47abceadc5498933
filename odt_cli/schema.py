"""The ``--json`` report, schema 3: one object per input, the same shape per command.

``odt stats --json``, ``odt improve --json`` and ``odt generate --json`` write
one JSON object per input (one per line in a batch, in the order of the inputs;
``--json FILE`` for a single IN OUT run writes it indented).  Every object of a
command has the same keys with the same types; a key absent from an object is
absent because it does not apply (``error`` on a success, ``surface`` when the
input was a tet mesh), never because it changed type.  Later schemas may add
keys; none is removed or renamed without a new ``schema`` number.

Every object
    ``schema`` (int, 3), ``command`` ("stats", "improve" or "generate"),
    ``file`` (str: the input, as given).
    On failure also ``error`` (str, one line) and nothing else but
    ``output_file`` (improve, generate).

A *stats object* (an ``odt stats`` line, and ``input`` / ``output`` below)
    ``file`` (str), ``points``, ``tets``, ``boundary_faces`` (int),
    ``volume`` (float), ``inverted``, ``zero_volume`` (int),
    ``radius_ratio`` {``min``, ``mean``, ``max``} (float),
    ``below`` {``threshold`` (float), ``count`` (int)},
    ``dihedral_deg`` {``min``, ``max``} (float, degrees),
    ``mean_ratio`` {``min``, ``mean``} (float), ``odt_energy`` (float),
    ``regions``, ``interface_faces``, ``embedded_faces``, ``free_vertices``
    (int), ``edge_length`` {``min``, ``median``, ``max``} (float),
    ``size_spread`` (float: the 95th over the 5th percentile of the vertex
    sizes), ``histogram`` {``radius_ratio_edges`` (list of float, rounded),
    ``counts`` (list of int)}.

``odt improve``
    ``output_file`` (str: the mesh written), ``input`` and ``output`` (stats
    objects of the mesh before and after), ``seconds`` (float: the
    improvement itself, setup to checks), ``stages`` {``read``,
    ``tetrahedralise`` (only for a surface), ``setup``, ``cycles``,
    ``quality_phase``, ``checks``, ``write``} (float seconds; they add up to
    the whole run), ``threads`` (int: the thread budget of the compiled
    kernels and fTetWild, ``--threads``), ``stop_reason`` (str),
    ``rolled_back`` (list of str),
    ``bad`` {``threshold`` (float: ``--threshold``), ``count``, ``locked``,
    ``locked_two_faces``, ``face_bound``, ``embedded`` (int)},
    ``boundary_shift`` (float),
    ``size`` {``sizing`` (str: "input", "uniform" or "field"),
    ``ratio_median``, ``ratio_p5``, ``ratio_p95``, ``moved_share``,
    ``moved_above`` (float)},
    ``notes`` (dict: topic -> the report's one line on what the user can do
    about the result; ``angles`` when the run was redone with the input's
    dihedral range kept, ``embedded`` when listed triangles hold most bad tets),
    ``cycles`` (list of {``cycle``, ``moved``, ``illegal``, ``fallback``,
    ``kept``, ``guarded``, ``flips``, ``quality_flips``, ``optimized`` (int),
    ``seconds`` (float), ``radius_ratio`` {``min``, ``mean``},
    ``below`` {``threshold``, ``count``}}), and, when the input was a
    surface, ``surface`` (a surface object).

``odt generate``
    ``output_file`` (str), ``surface`` (a surface object), ``output`` (the
    stats object of the tets written), ``stages`` {``read``,
    ``tetrahedralise``, ``measure``, ``write``} (float seconds), ``threads``
    (int).

A *surface object*
    ``points``, ``triangles``, ``welded``, ``degenerate``, ``flipped``,
    ``shells`` (int), ``edge_length`` (float: the target edge length used),
    ``seconds`` (float: checking and tetrahedralising the surface).

Example: ``odt improve *.msh --out-dir D --json - | jq -r
'select(.error == null) | [.file, .output.radius_ratio.min] | @tsv'``.
"""

from __future__ import annotations

SCHEMA = 3  # 3: one shape per command (output_file, command, stages; see above)

# Machine-checkable form of the description above (tests compare real lines
# with it): command -> key -> (type, when), when one of "always", "ok" (on
# success), "error" (on failure), "surface" (when the input was a surface).
STATS_OBJECT: dict[str, type] = {
    "file": str,
    "points": int,
    "tets": int,
    "boundary_faces": int,
    "volume": float,
    "inverted": int,
    "zero_volume": int,
    "radius_ratio": dict,
    "below": dict,
    "dihedral_deg": dict,
    "mean_ratio": dict,
    "odt_energy": float,
    "regions": int,
    "interface_faces": int,
    "embedded_faces": int,
    "free_vertices": int,
    "edge_length": dict,
    "size_spread": float,
    "histogram": dict,
}
SURFACE_OBJECT: dict[str, type] = {
    "points": int,
    "triangles": int,
    "welded": int,
    "degenerate": int,
    "flipped": int,
    "shells": int,
    "edge_length": float,
    "seconds": float,
}
_COMMON = {
    "schema": (int, "always"),
    "command": (str, "always"),
    "file": (str, "always"),
    "error": (str, "error"),
}
KEYS: dict[str, dict[str, tuple[type, str]]] = {
    "stats": {
        **_COMMON,
        **{k: (t, "ok") for k, t in STATS_OBJECT.items() if k != "file"},
    },
    "improve": {
        **_COMMON,
        "output_file": (str, "always"),
        "input": (dict, "ok"),
        "output": (dict, "ok"),
        "seconds": (float, "ok"),
        "stages": (dict, "ok"),
        "threads": (int, "ok"),
        "stop_reason": (str, "ok"),
        "rolled_back": (list, "ok"),
        "bad": (dict, "ok"),
        "boundary_shift": (float, "ok"),
        "size": (dict, "ok"),
        "notes": (dict, "ok"),
        "cycles": (list, "ok"),
        "surface": (dict, "surface"),
    },
    "generate": {
        **_COMMON,
        "output_file": (str, "always"),
        "surface": (dict, "ok"),
        "output": (dict, "ok"),
        "stages": (dict, "ok"),
        "threads": (int, "ok"),
    },
}
STAGES: dict[str, tuple[str, ...]] = {
    "improve": ("read", "setup", "cycles", "quality_phase", "checks", "write"),
    "generate": ("read", "tetrahedralise", "measure", "write"),
}

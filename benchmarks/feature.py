"""The refined feature of a graded mesh, shared by graded.py and sizing.py."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Feature:
    """The refined feature of a graded mesh.

    Attributes
    ----------
    kind : {"point", "plane", "axis", "segment"}
        What ``origin`` and ``direction`` describe.
    origin : tuple of 3 float
        The point; a point of the plane or the axis; the segment's start.
    direction : tuple of 3 float
        Unused for a point; the plane's normal; the axis' direction; the
        segment's end minus its start (any length except for the segment).
    """

    kind: str
    origin: tuple[float, float, float]
    direction: tuple[float, float, float] = (0.0, 0.0, 0.0)

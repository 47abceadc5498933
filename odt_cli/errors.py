"""The exceptions ``odt`` raises on purpose.

Every message says what was expected, what was found and, where it helps, what to
do; the CLI prints it on one line after ``Error:`` and exits with status 2.
"""

from __future__ import annotations


class OdtError(Exception):
    """Base class of every error ``odt`` reports to the user."""


class InvalidMeshError(OdtError, ValueError):
    """The mesh is not a valid tetrahedral mesh (bad indices, shapes, values)."""


class MeshReadError(OdtError):
    """A file could not be read as a tetrahedral mesh."""


class MeshWriteError(OdtError):
    """A mesh could not be written where or how the user asked."""


class UsageError(OdtError):
    """The command line asks for something that cannot be done."""


class CoreMissingError(OdtError):
    """The compiled core (``odt_cli.engine._core``) is missing or was built for
    another Python: the install did not build it, or the environment changed."""

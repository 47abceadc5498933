"""What the command line says: exit statuses, ``Error:`` lines, notes, data lines.

Human output goes to stderr (through rich, which honours ``NO_COLOR`` and non-TTY
streams); stdout carries only the data asked for (``--json -``, ``--csv -``).
Every message is one line: paths may contain newlines, and markup in a path is
escaped.  The streams are looked up at each call, so a test runner that swaps
``sys.stdout`` and ``sys.stderr`` sees everything.
"""

from __future__ import annotations

import enum
import logging
import sys
from typing import Any, NoReturn


class Exit(enum.IntEnum):
    """Documented exit statuses."""

    OK = 0
    INTERNAL = 1
    BAD_INPUT = 2
    BELOW_TARGET = 3
    INTERRUPTED = 130  # 128 + SIGINT, as shells report a Ctrl-C


def console() -> Any:
    """A rich console on the current ``sys.stderr``."""
    from rich.console import Console

    return Console(stderr=True)


def one_line(message: object) -> str:
    """``message`` on one line (our messages are, but paths may hold newlines)."""
    return " ".join(str(message).split())


def error(message: object) -> None:
    """Print ``Error: message`` on stderr."""
    from rich.markup import escape

    console().print(
        f"[red]Error:[/red] {escape(one_line(message))}",
        highlight=False,
        soft_wrap=True,
    )


def note(message: object) -> None:
    """Print one plain line on stderr."""
    from rich.markup import escape

    console().print(escape(one_line(message)), highlight=False, soft_wrap=True)


def bad_input(message: object) -> NoReturn:
    """Say ``Error: message`` and exit with status 2 (usage or bad input)."""
    error(message)
    sys.exit(Exit.BAD_INPUT)


def from_interrupt(err: BaseException) -> bool:
    """Whether ``err`` is a Ctrl-C in disguise.

    A SIGINT that arrives inside compiled code can surface as a ``SystemError``
    ("returned a result with an exception set") whose cause is the
    ``KeyboardInterrupt``; it must end the run as an interrupt, not a bug.
    """
    seen: set[int] = set()
    current: BaseException | None = err
    while current is not None and id(current) not in seen:
        if isinstance(current, KeyboardInterrupt):
            return True
        seen.add(id(current))
        current = current.__cause__ or current.__context__
    return False


def emit(text: str) -> None:
    """Write one line of data to stdout and flush it (a pipe sees it at once)."""
    sys.stdout.write(text + "\n")
    sys.stdout.flush()


class _StderrHandler(logging.Handler):
    """Log records as ``Warning: ...`` lines on the *current* ``sys.stderr``."""

    def emit(self, record: logging.LogRecord) -> None:
        label = "Warning" if record.levelno >= logging.WARNING else "Note"
        sys.stderr.write(f"{label}: {one_line(record.getMessage())}\n")


def configure_logging(debug: bool) -> None:
    """Engine warnings reach the user as one line each; meshio's notes with --debug."""
    log = logging.getLogger("odt_cli")
    if not any(isinstance(h, _StderrHandler) for h in log.handlers):
        log.addHandler(_StderrHandler())
    log.setLevel(logging.INFO if debug else logging.WARNING)
    log.propagate = False

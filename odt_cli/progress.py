"""What a run shows while it works, on stderr: every stage of every input.

A task reports :class:`Event` objects (a stage starts, a cycle ends, the input is
done); a :class:`Display` shows them:

* on a terminal, a live rich display: one row per running input with its stage,
  its cycles as a bar and the time so far (and, for a batch, a row of inputs
  done); it disappears when the run ends;
* otherwise (a log, a pipe, CI), one plain line per finished stage and per
  cycle, each naming its input, so a log of a long batch reads as it runs.

``-q`` shows nothing; ``-v`` adds each cycle's detail and each input's time per
stage (on a terminal too, printed above the live rows).  Nothing here touches
stdout.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

QUIET, NORMAL, VERBOSE = -1, 0, 1

# Stages whose own line only -v prints: short bookkeeping, or (cycles) a stage
# whose cycles have their own lines.
MINOR_STAGES = frozenset({"setup", "cycles", "checks", "measure"})

# How ``stages`` in the JSON report and the -v summary name the stage groups.
GROUP_LABELS = {"quality_phase": "quality phase"}


@dataclass(frozen=True)
class Event:
    """One thing a task tells the display (picklable: it crosses processes).

    ``kind`` is ``"stage"`` (``name`` starts; ``group`` is what it counts under
    in ``stages``), ``"cycle"`` (``info``: the cycle's figures, ``total``), or
    ``"done"`` (``info["stages"]``: seconds per group).  ``elapsed``: seconds
    since the input started.
    """

    kind: str
    name: str = ""
    elapsed: float = 0.0
    group: str = ""
    info: dict[str, Any] = field(default_factory=dict)


def cycle_text(info: dict[str, Any], total: int, verbosity: int) -> str:
    """``cycle 3/10 (0.41 s): min 0.0123, mean 0.6543`` (and, with -v, counts)."""
    text = (
        f"cycle {info['cycle']}/{total} ({info['seconds']:.2f} s): "
        f"min {info['rho_min']:.4g}, mean {info['rho_mean']:.4f}"
    )
    if verbosity >= VERBOSE:
        text += (
            f", {info['below']:,} below {info['threshold']:g}; moved "
            f"{info['moved']:,}, illegal {info['illegal']:,} (fallback "
            f"{info['fallback']:,}, kept {info['kept']:,}), guarded "
            f"{info['guarded']:,}, flips {info['flips']:,}, quality flips "
            f"{info['quality_flips']:,}, optimized {info['optimized']:,}"
        )
    return text


def stages_text(stages: dict[str, float]) -> str:
    """``read 0.02 s, cycles 3.10 s, ...; total 3.5 s``."""
    parts = [f"{GROUP_LABELS.get(k, k)} {v:.2f} s" for k, v in stages.items()]
    return f"stages: {', '.join(parts)}; total {sum(stages.values()):.2f} s"


@dataclass
class _Input:
    label: str
    stage: str = ""
    group: str = ""
    since: float = 0.0
    row: Any = None  # the live display's task id


class Display:
    """Shows the events of one command's inputs (see the module docstring).

    Use as a context manager; :meth:`event` and :meth:`line` may be called from
    the main thread only.
    """

    def __init__(
        self,
        labels: list[str],
        *,
        verbosity: int,
        cycles: int = 0,
        console: Any = None,
        batch: bool = False,
    ) -> None:
        self._con = console
        self.verbosity = verbosity
        self.live = verbosity > QUIET and bool(self.con.is_terminal)
        self.cycles = cycles
        self.batch = batch
        self.inputs = [_Input(Path(label).name) for label in labels]
        self.progress: Any = None
        self.overall: Any = None
        self.done = 0

    @property
    def con(self) -> Any:
        """The rich console, made on first use (-q never needs one: rich's
        import is a fifth of odt's start-up)."""
        if self._con is None:
            from .console import console as make_console

            self._con = make_console()
        return self._con

    # --------------------------------------------------------------- set-up
    def __enter__(self) -> Display:
        if self.live:
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                SpinnerColumn,
                TextColumn,
                TimeElapsedColumn,
            )

            self.progress = Progress(
                SpinnerColumn(),
                TextColumn("{task.description}"),
                BarColumn(bar_width=20),
                MofNCompleteColumn(),
                TimeElapsedColumn(),
                console=self.con,
                transient=True,
            )
            self.progress.start()
            if self.batch:
                self.overall = self.progress.add_task(
                    "inputs done", total=len(self.inputs)
                )
        return self

    def __exit__(self, *exc: object) -> None:
        if self.progress is not None:
            self.progress.stop()
            self.progress = None

    # --------------------------------------------------------------- output
    def line(self, text: str) -> None:
        """Print one plain line (above the live rows, on a terminal)."""
        from rich.markup import escape

        from .console import one_line

        self.con.print(escape(one_line(text)), highlight=False, soft_wrap=True)

    def _say(self, text: str, *, minor: bool = False) -> None:
        level = VERBOSE if minor else NORMAL
        if self.verbosity >= level and (not self.live or self.verbosity >= VERBOSE):
            self.line(text)

    def note(self, text: str) -> None:
        """A line every mode but -q shows (on a terminal too)."""
        if self.verbosity > QUIET:
            self.line(text)

    # --------------------------------------------------------------- events
    def event(self, index: int, ev: Event) -> None:
        """Show what input ``index`` reports."""
        if self.verbosity <= QUIET:
            return
        state = self.inputs[index]
        if ev.kind == "stage":
            self._end_stage(state, ev.elapsed)
            state.stage, state.group, state.since = ev.name, ev.group, ev.elapsed
            if ev.info.get("announce"):
                self.note(f"{state.label}: {ev.info['announce']}")
            self._update(state, self._label(ev.name, ev.group))
        elif ev.kind == "cycle":
            total = int(ev.info.get("total", self.cycles))
            self._say(f"{state.label}: {cycle_text(ev.info, total, self.verbosity)}")
            self._update(
                state,
                f"cycle {ev.info['cycle']}/{total}: min {ev.info['rho_min']:.3f} "
                f"mean {ev.info['rho_mean']:.3f}",
                completed=int(ev.info["cycle"]),
                total=total,
            )
        elif ev.kind == "done":
            self._end_stage(state, ev.elapsed)
            state.stage = ""
            stages = ev.info.get("stages")
            if stages:
                self._say(f"{state.label}: {stages_text(stages)}", minor=True)
            if state.row is not None:
                self.progress.remove_task(state.row)
                state.row = None

    def finished(self, text: str | None = None) -> None:
        """Count an input as done (a batch), printing ``text`` if given."""
        self.done += 1
        if self.overall is not None:
            self.progress.update(self.overall, completed=self.done)
        if text is not None:
            self.note(text)

    def _label(self, name: str, group: str) -> str:
        return f"quality phase: {name}" if group == "quality_phase" else name

    def _end_stage(self, state: _Input, now: float) -> None:
        if not state.stage:
            return
        minor = state.stage in MINOR_STAGES
        label = self._label(state.stage, state.group)
        self._say(f"{state.label}: {label} ({now - state.since:.2f} s)", minor=minor)

    def _update(
        self,
        state: _Input,
        what: str,
        *,
        completed: int | None = None,
        total: int | None = None,
    ) -> None:
        if self.progress is None:
            return
        from rich.markup import escape

        text = escape(f"{state.label}: {what}")
        if state.row is None:
            state.row = self.progress.add_task(text, total=total or self.cycles or None)
        self.progress.update(
            state.row,
            refresh=True,  # draw every stage, however short, not 10 per second
            description=text,
            **({} if completed is None else {"completed": completed}),
            **({} if total is None else {"total": total}),
        )

"""Running tasks: here, in ``--jobs N`` local processes, or on a Dask cluster.

:class:`Runner` yields each task's outcome as it finishes and passes on the
events the tasks report (from worker processes through a queue); :func:`run_batch`
shows and reports them: an ``Error:`` line per failure as it happens, each JSON
line and CSV row written as soon as its input (and every earlier one) is done,
the plot and the summary table at the end.  Interrupted (Ctrl-C), it keeps what
finished, says what did not, and re-raises for ``run`` to exit 130.
:func:`single` and :func:`finish_single` do the same for one ``IN OUT`` run,
where a bad input exits 2 at once.
"""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Callable, Generator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, TextIO

from .console import Exit, bad_input, console, emit, error, note
from .errors import CoreMissingError, OdtError
from .progress import NORMAL, QUIET, Display, Event
from .tasks import Outcome, Task, internal_outcome, perform, run_task

OnEvent = Callable[[int, Event], None]


class Runner:
    """Runs tasks here, in local processes, or on a Dask cluster.

    Created before any work so that a missing package or an unreachable
    scheduler is a usage error with nothing written.
    """

    def __init__(self, *, jobs: int, scheduler: str | None, debug: bool) -> None:
        from .errors import UsageError

        self.jobs, self.scheduler, self.debug = jobs, scheduler, debug
        self.client: Any = None
        self.pool: Any = None
        if scheduler:
            try:
                from distributed import Client
            except ImportError:
                raise UsageError(
                    "--scheduler needs dask.distributed; install it with "
                    "pip install 'odt[dask]'"
                ) from None
            try:
                self.client = Client(scheduler, timeout=10, set_as_default=False)
            except (OSError, TimeoutError, ValueError) as err:
                raise UsageError(
                    f"cannot connect to the Dask scheduler at {scheduler} "
                    f"({type(err).__name__}: {err})"
                ) from None

    def run(
        self, tasks: Sequence[Task], on_event: OnEvent | None = None
    ) -> Generator[tuple[int, Outcome], None, None]:
        """Yield ``(index, outcome)`` for every task, as each finishes.

        ``on_event(index, event)`` gets the tasks' stage and cycle events (not
        from a Dask cluster), each before its task's outcome.
        """
        if self.client is not None:
            yield from self._dask(tasks)
        elif self.jobs > 1 and len(tasks) > 1:
            yield from self._processes(tasks, min(self.jobs, len(tasks)), on_event)
        else:
            for i, task in enumerate(tasks):
                sink = None if on_event is None else _bind(on_event, i)
                yield i, run_task(task, sink)

    def close(self) -> None:
        """Stop whatever still runs (after an interrupt) and let go of it."""
        if self.pool is not None:
            _stop_pool(self.pool)
            self.pool = None
        if self.client is not None:
            self.client.close()
            self.client = None

    def _processes(
        self, tasks: Sequence[Task], workers: int, on_event: OnEvent | None
    ) -> Generator[tuple[int, Outcome], None, None]:
        import concurrent.futures as cf
        import multiprocessing

        from .engine.core import available_cores

        # share the cores: fTetWild and the engine's compiled loops are threaded
        explicit = tasks[0].threads > 0
        threads = tasks[0].threads if explicit else max(1, available_cores() // workers)
        # spawn, not fork: a forked child of a process whose BLAS or numba
        # threads are running can deadlock
        context = multiprocessing.get_context("spawn")
        events = context.SimpleQueue() if on_event is not None else None
        self.pool = pool = cf.ProcessPoolExecutor(
            max_workers=workers,
            mp_context=context,
            initializer=_init_worker,
            initargs=(threads, explicit, self.debug, events),
        )
        futures = {
            pool.submit(_in_worker, replace(task, threads=threads), i): i
            for i, task in enumerate(tasks)
        }
        pending = set(futures)
        while pending:
            done, pending = cf.wait(pending, timeout=0.1, return_when="FIRST_COMPLETED")
            _drain(events, on_event)
            for future in sorted(done, key=futures.__getitem__):
                i = futures[future]
                try:
                    outcome = future.result()
                except Exception as err:  # the worker died (memory, signal, ...)
                    outcome = internal_outcome(tasks[i], err)
                yield i, outcome
        self.pool = None
        pool.shutdown()

    def _dask(
        self, tasks: Sequence[Task]
    ) -> Generator[tuple[int, Outcome], None, None]:
        from distributed import as_completed

        # absolute paths: a worker has its own working directory (and, in
        # threads, must not depend on one; see tetwild._scratch_directory)
        futures = [
            self.client.submit(run_task, task.absolute(), pure=False) for task in tasks
        ]
        index = {future.key: i for i, future in enumerate(futures)}
        try:
            # not the default client (set_as_default=False), so name its loop
            for future in as_completed(futures, loop=self.client.loop):
                i = index[future.key]
                try:
                    outcome = future.result()
                except Exception as err:  # the worker died or lost the task
                    outcome = internal_outcome(tasks[i], err)
                yield i, outcome
        except BaseException:
            self.client.cancel(futures)
            raise


def _bind(on_event: OnEvent, index: int) -> Callable[[Event], None]:
    return lambda event: on_event(index, event)


def _drain(events: Any, on_event: OnEvent | None) -> None:
    while events is not None and on_event is not None and not events.empty():
        on_event(*events.get())


def _stop_pool(pool: Any) -> None:
    """Cancel what has not started and end the workers (they clean up first)."""
    # shutdown() forgets the processes: take them first
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        proc.terminate()  # SIGTERM: see _on_terminate
    for proc in procs:
        proc.join(timeout=5)
        if proc.is_alive():  # inside a long compiled loop: no clean-up possible
            proc.kill()
            proc.join(timeout=5)


# ------------------------------------------------------------ worker side
_EVENTS: Any = None  # the queue to the parent's display, in a worker process
_BUSY = False  # whether the worker is running a task


class _Terminated(BaseException):
    """Raised in a worker's task when the parent ends it (after a Ctrl-C)."""


def _on_terminate(signum: int, frame: Any) -> None:
    if _BUSY:
        raise _Terminated  # unwinds the task: a half-written output is removed
    os._exit(128 + signum)


def _init_worker(threads: int, explicit: bool, debug: bool, events: Any) -> None:
    """Set up a local worker process: signals, thread budget, logging, events.

    Ctrl-C reaches every process of the terminal's group: the workers ignore it
    and the parent ends them, so no worker prints a traceback.
    """
    global _EVENTS
    from .console import configure_logging

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _on_terminate)
    for name in ("OMP_NUM_THREADS",):  # before numpy's BLAS starts its threads
        if explicit:
            os.environ[name] = str(threads)
        else:
            os.environ.setdefault(name, str(threads))
    configure_logging(debug)
    _EVENTS = events


def _in_worker(task: Task, index: int) -> Outcome:
    global _BUSY
    sink = None
    if _EVENTS is not None:
        queue = _EVENTS

        def sink(event: Event) -> None:
            queue.put((index, event))

    _BUSY = True
    try:
        return run_task(task, sink)
    except _Terminated:
        os._exit(128 + signal.SIGTERM)
    finally:
        _BUSY = False


class InOrder:
    """Hands out finished outcomes in input order, as soon as each can go."""

    def __init__(self, n: int) -> None:
        self.done: list[Outcome | None] = [None] * n
        self.next = 0

    def add(self, i: int, outcome: Outcome) -> list[Outcome]:
        """Record ``outcome``; return those now ready, in input order."""
        self.done[i] = outcome
        ready = []
        while self.next < len(self.done) and self.done[self.next] is not None:
            ready.append(self.done[self.next])
            self.next += 1
        return [o for o in ready if o is not None]

    def held(self) -> list[Outcome]:
        """Finished outcomes still waiting for an earlier input."""
        return [o for o in self.done[self.next :] if o is not None]

    def missing(self) -> list[int]:
        """The inputs not finished."""
        return [i for i, o in enumerate(self.done) if o is None]


def exit_status(outcomes: Sequence[Outcome]) -> Exit:
    """The worst status among a batch's outcomes."""
    if any(o.internal for o in outcomes):
        return Exit.INTERNAL
    if any(not o.ok for o in outcomes):
        return Exit.BAD_INPUT
    return Exit.OK


def below_target(outcomes: Sequence[Outcome], fail_below: float | None) -> bool:
    """Say which results are under ``--fail-below`` (one line each, even with -q)."""
    if fail_below is None:
        return False
    low = [o for o in outcomes if o.ok and o.after.radius_ratio_min < fail_below]
    for o in low:
        name = o.dst if o.kind == "improve" else o.src
        note(
            f"{name}: minimum radius ratio {o.after.radius_ratio_min:.6g} is below "
            f"--fail-below {fail_below:g}"
        )
    return bool(low)


# ------------------------------------------------------------------ reports
@dataclass(frozen=True)
class Reports:
    """Where a command's reports go (``None``: not asked; ``"-"``: stdout)."""

    json: str | None = None
    csv: str | None = None
    plot: Path | None = None


def require_plotting(path: Path) -> None:
    """Refuse ``--plot`` before any work: matplotlib missing, or an unknown suffix."""
    from .plot import plot_format

    plot_format(path)


def write_plot(path: Path, outcomes: Sequence[Outcome], title: str) -> None:
    """Draw the histograms (pooled over a batch) and, for one mesh, its cuts."""
    from .paths import write_bytes_atomic
    from .plot import add_histograms, plot_format, quality_plot

    drawn = [o.hist for o in outcomes if o.ok and o.hist is not None]
    before = after = None
    for hist in drawn:
        before = add_histograms(before, hist["before"])
        if "after" in hist:
            after = add_histograms(after, hist["after"])
    if before is None:
        note(f"{path}: not drawn, no input succeeded")
        return
    cuts = drawn[0].get("cuts", []) if len(drawn) == 1 else []
    image = quality_plot(before, after, title, cuts=cuts, file_format=plot_format(path))
    write_bytes_atomic(path, image)


class _Streams:
    """A batch's ``--json`` lines and ``--csv`` rows, written as inputs finish."""

    def __init__(self, reports: Reports, kind: str) -> None:
        import csv

        from .report import IMPROVE_CSV_FIELDS, STATS_CSV_FIELDS

        self.kind = kind
        self.files: list[TextIO] = []
        self.json = self._open(reports.json)
        self.csv_out = self._open(reports.csv)
        self.fields = STATS_CSV_FIELDS if kind == "stats" else IMPROVE_CSV_FIELDS
        self.csv: Any = None
        if self.csv_out is not None:
            self.csv = csv.DictWriter(
                self.csv_out, fieldnames=list(self.fields), lineterminator="\n"
            )
            self.csv.writeheader()
            self.csv_out.flush()

    def _open(self, value: str | None) -> TextIO | None:
        from .errors import MeshWriteError

        if not value:
            return None
        if value == "-":
            return sys.stdout
        try:
            fh = open(value, "w", encoding="utf-8")  # noqa: SIM115 - closed in close()
        except OSError as err:
            raise MeshWriteError(
                f"{value}: cannot write ({err.strerror or err})"
            ) from None
        self.files.append(fh)
        return fh

    def write(self, outcome: Outcome) -> None:
        from .report import csv_row_values, improve_csv_rows, stats_csv_row

        if self.json is not None:
            self.json.write(_dumps(outcome.json_line()) + "\n")
            self.json.flush()
        if self.csv is not None:
            if not outcome.ok:
                rows = [
                    {"file": outcome.src, "output": outcome.dst, "error": outcome.error}
                ]
            elif self.kind == "stats":
                rows = [stats_csv_row(outcome.report or {})]
            elif self.kind == "improve":
                rows = improve_csv_rows(outcome.report or {})
            else:
                rows = []
            for row in rows:
                self.csv.writerow(csv_row_values(self.fields, row))
            self.csv_out.flush()  # type: ignore[union-attr]

    def close(self) -> None:
        for fh in self.files:
            fh.close()
        self.files = []


def _write_report(value: str | None, text: str) -> None:
    from .paths import write_text_atomic

    if value == "-":
        sys.stdout.write(text)
        sys.stdout.flush()
    elif value:
        write_text_atomic(Path(value), text)


def _dumps(obj: Any, indent: int | None = None) -> str:
    import json

    return json.dumps(obj, indent=indent)


# -------------------------------------------------------------------- single
def single(task: Task, *, verbosity: int) -> Outcome:
    """Run one IN OUT task here: bad input exits 2, a bug propagates to ``run``."""
    cycles = getattr(task.options, "cycles", 0)
    try:
        with Display([task.src_label], verbosity=verbosity, cycles=cycles) as display:
            return perform(task, _bind(display.event, 0))
    except CoreMissingError as err:
        error(err)
        sys.exit(Exit.INTERNAL)
    except OdtError as err:
        bad_input(err)


def finish_single(
    outcome: Outcome, reports: Reports, *, verbosity: int, kind: str
) -> None:
    """Write the reports of one IN OUT run and print its table."""
    from .paths import write_text_atomic
    from .report import (
        IMPROVE_CSV_FIELDS,
        csv_text,
        improve_csv_rows,
        render_improve,
        render_stats,
    )

    report = outcome.json_line()
    try:
        if reports.json == "-":
            emit(_dumps(report))
        elif reports.json:
            write_text_atomic(Path(reports.json), _dumps(report, indent=2) + "\n")
        if reports.csv:
            _write_report(
                reports.csv, csv_text(IMPROVE_CSV_FIELDS, improve_csv_rows(report))
            )
        if reports.plot is not None:
            what = f"after {outcome.cycles} cycles" if kind == "improve" else "fTetWild"
            write_plot(reports.plot, [outcome], f"{Path(outcome.src).name}: {what}")
    except OdtError as err:
        bad_input(err)
    if verbosity <= QUIET:
        return
    con = console()
    if kind == "improve":
        render_improve(
            outcome.before, outcome.after, outcome.cycles, con, extra=outcome.notes
        )
    else:
        render_stats([(str(outcome.dst), outcome.after)], con, histogram=True)
        for key, value in outcome.notes.items():
            note(f"{key}: {value}")


# --------------------------------------------------------------------- batch
def run_batch(
    runner: Runner,
    tasks: Sequence[Task],
    reports: Reports,
    *,
    verbosity: int,
    debug: bool,
) -> list[Outcome]:
    """Run a batch: show its progress, write each JSON line and CSV row as its
    input finishes (in input order), then the plot and the summary table.

    ``odt stats`` passes its tasks here too: its rows go to stdout, its table
    (and, for up to three files, histograms) to stderr; it shows no per-stage
    lines unless ``-v``.

    Raises
    ------
    KeyboardInterrupt
        After saying which inputs did not finish; what finished is written.
    """
    from .report import render_batch, render_stats

    kind = tasks[0].kind if tasks else "stats"
    stats = kind == "stats"
    n = len(tasks)
    try:
        streams = _Streams(reports, kind)
    except OdtError as err:
        bad_input(err)
    order = InOrder(n)
    outcomes: list[Outcome] = []
    display = Display(
        [t.src_label for t in tasks],
        verbosity=verbosity if not stats or verbosity != NORMAL else QUIET,
        cycles=getattr(tasks[0].options, "cycles", 0) if tasks else 0,
        batch=not stats,
    )
    results = runner.run(tasks, display.event)
    try:
        with display:
            for i, outcome in results:
                if not outcome.ok:
                    display.finished()
                    error(outcome.error or "")
                    if outcome.trace and debug:
                        sys.stderr.write(outcome.trace)
                elif stats:
                    display.finished()
                else:
                    display.finished(
                        f"[{display.done + 1}/{n}] {outcome.src} -> {outcome.dst} "
                        f"({outcome.seconds:.1f} s)"
                    )
                for ready in order.add(i, outcome):
                    streams.write(ready)
                    outcomes.append(ready)
    except KeyboardInterrupt:
        results.close()
        runner.close()
        _interrupted(tasks, order, streams, reports)
        raise
    finally:
        results.close()
        runner.close()
        streams.close()
    try:
        if reports.plot is not None:
            done = [o.src for o in outcomes if o.ok]
            title = f"{len(done)} meshes, pooled"
            if len(done) == 1:
                title = Path(done[0]).name
            write_plot(reports.plot, outcomes, title)
    except OdtError as err:
        bad_input(err)
    if verbosity <= QUIET:
        pass
    elif stats:
        rows = [(o.src, o.after) for o in outcomes if o.ok]
        if rows and not (reports.json or reports.csv):
            render_stats(rows, console(), histogram=len(rows) <= 3)
    else:
        render_batch([_batch_row(o) for o in outcomes], console())
    return outcomes


def _interrupted(
    tasks: Sequence[Task], order: InOrder, streams: _Streams, reports: Reports
) -> None:
    """Write what finished but waited for an earlier input; say what did not."""
    for outcome in order.held():
        streams.write(outcome)
    missing = [tasks[i].src_label for i in order.missing()]
    shown = ", ".join(missing[:5]) + (
        f" and {len(missing) - 5} more" if len(missing) > 5 else ""
    )
    kept = [f for f in (reports.json, reports.csv) if f and f != "-"]
    note(
        f"interrupted: {len(tasks) - len(missing)} of {len(tasks)} inputs finished"
        + (f" (reported in {' and '.join(kept)})" if kept else "")
        + (f"; not finished: {shown}" if missing else "")
    )


def _batch_row(outcome: Outcome) -> dict[str, Any]:
    row: dict[str, Any] = {
        "file": outcome.src,
        "output": outcome.dst or "",
        "error": outcome.error,
    }
    if outcome.ok and outcome.after is not None:
        a, b = outcome.after, outcome.before
        row["tets"] = f"{a.tets:,}"
        row["min_out"] = f"{a.radius_ratio_min:.3g}"
        row["mean_out"] = f"{a.radius_ratio_mean:.3f}"
        if b is not None:
            row["min_in"] = f"{b.radius_ratio_min:.3g}"
            row["mean_in"] = f"{b.radius_ratio_mean:.3f}"
        row["seconds"] = f"{outcome.seconds:.1f}"
    return row

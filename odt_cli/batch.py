"""Running tasks: here, in ``--jobs N`` local processes, or on a Dask cluster.

:class:`Runner` yields each task's outcome as it finishes; :func:`run_batch`
reports them: an ``Error:`` line per failure as it happens, JSON lines and CSV
rows in input order, the plot and the summary table at the end.  :func:`single`
and :func:`finish_single` do the same for one ``IN OUT`` run, where a bad input
exits 2 at once.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from .console import Exit, bad_input, console, emit, error, note
from .errors import OdtError
from .tasks import TASKS, Outcome, Task, internal_outcome, run_task


class Runner:
    """Runs tasks here, in local processes, or on a Dask cluster.

    Created before any work so that a missing package or an unreachable
    scheduler is a usage error with nothing written.
    """

    def __init__(self, *, jobs: int, scheduler: str | None, debug: bool) -> None:
        from .errors import UsageError

        self.jobs, self.scheduler, self.debug = jobs, scheduler, debug
        self.client: Any = None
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

    def run(self, tasks: Sequence[Task]) -> Iterator[tuple[int, Outcome]]:
        """Yield ``(index, outcome)`` for every task, as each finishes."""
        if self.client is not None:
            yield from self._dask(tasks)
        elif self.jobs > 1 and len(tasks) > 1:
            yield from self._processes(tasks, min(self.jobs, len(tasks)))
        else:
            for i, task in enumerate(tasks):
                yield i, run_task(task)

    def close(self) -> None:
        if self.client is not None:
            self.client.close()
            self.client = None

    def _processes(
        self, tasks: Sequence[Task], workers: int
    ) -> Iterator[tuple[int, Outcome]]:
        import concurrent.futures as cf
        import multiprocessing

        # share the cores: fTetWild and the engine's compiled loops are threaded
        threads = max(1, (os.cpu_count() or 1) // workers)
        # spawn, not fork: a forked child of a process whose BLAS or numba
        # threads are running can deadlock
        pool = cf.ProcessPoolExecutor(
            max_workers=workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_init_worker,
            initargs=(threads, self.debug),
        )
        try:
            futures = {
                pool.submit(run_task, replace(task, threads=threads)): i
                for i, task in enumerate(tasks)
            }
            for future in cf.as_completed(futures):
                i = futures[future]
                try:
                    outcome = future.result()
                except Exception as err:  # the worker died (memory, signal, ...)
                    outcome = internal_outcome(tasks[i], err)
                yield i, outcome
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown()

    def _dask(self, tasks: Sequence[Task]) -> Iterator[tuple[int, Outcome]]:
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


def _init_worker(threads: int, debug: bool) -> None:
    """Set up a local worker process: thread budget (before numba loads), logging."""
    from .console import configure_logging

    os.environ.setdefault("NUMBA_NUM_THREADS", str(threads))
    os.environ.setdefault("OMP_NUM_THREADS", str(threads))
    configure_logging(debug)


def in_order(
    results: Iterator[tuple[int, Outcome]], n: int
) -> Iterator[tuple[Outcome, bool]]:
    """Yield ``(outcome, finished_now)`` for each finished task, then flush in order.

    Every outcome is yielded once with ``finished_now=True`` as soon as it arrives
    (for progress lines), and once more with ``False`` in input order, as soon as
    all earlier ones are in (for output that must follow the inputs' order).
    """
    done: list[Outcome | None] = [None] * n
    next_i = 0
    for i, outcome in results:
        done[i] = outcome
        yield outcome, True
        while next_i < n and done[next_i] is not None:
            ready = done[next_i]
            assert ready is not None
            yield ready, False
            next_i += 1


def exit_status(outcomes: Sequence[Outcome]) -> Exit:
    """The worst status among a batch's outcomes."""
    if any(o.internal for o in outcomes):
        return Exit.INTERNAL
    if any(not o.ok for o in outcomes):
        return Exit.BAD_INPUT
    return Exit.OK


# ------------------------------------------------------------------ reports
@dataclass(frozen=True)
class Reports:
    """Where a command's reports go (``None``: not asked; ``"-"``: stdout)."""

    json: str | None = None
    csv: str | None = None
    plot: Path | None = None


def require_plotting() -> None:
    """Refuse ``--plot`` before any work when matplotlib is missing."""
    from .errors import UsageError

    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise UsageError(
            "--plot needs matplotlib; install it with pip install 'odt[plot]'"
        ) from None


def write_plot(path: Path, outcomes: Sequence[Outcome], title: str) -> None:
    """Draw the histograms (pooled over a batch) and, for one mesh, its cuts."""
    from .paths import write_bytes_atomic
    from .report import add_histograms, plot_format, quality_plot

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


def _write_report(value: str | None, text: str) -> None:
    from .paths import write_text_atomic

    if value == "-":
        sys.stdout.write(text)
        sys.stdout.flush()
    elif value:
        write_text_atomic(Path(value), text)


# -------------------------------------------------------------------- single
def single(task: Task, *, quiet: bool, cycles: int) -> Outcome:
    """Run one IN OUT task here: bad input exits 2, a bug propagates to ``run``."""
    from .progress import CycleBar, compile_note

    con = console()
    show = not quiet and con.is_terminal
    if task.kind == "improve":
        compile_note(con, quiet)
    try:
        with CycleBar(con, cycles, show) as advance:
            return TASKS[task.kind](task, advance)
    except OdtError as err:
        bad_input(err)


def finish_single(
    outcome: Outcome, reports: Reports, *, quiet: bool, kind: str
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

    report = outcome.report
    assert report is not None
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
    if quiet:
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


def _dumps(obj: Any, indent: int | None = None) -> str:
    import json

    return json.dumps(obj, indent=indent)


# --------------------------------------------------------------------- batch
def run_batch(
    runner: Runner,
    tasks: Sequence[Task],
    reports: Reports,
    *,
    quiet: bool,
    debug: bool,
) -> list[Outcome]:
    """Run a batch; stream JSON lines in input order; write the reports; summarise.

    ``odt stats`` passes its tasks here too: its rows go to stdout, its table
    (and, for up to three files, histograms) to stderr.
    """
    from .report import (
        IMPROVE_CSV_FIELDS,
        STATS_CSV_FIELDS,
        csv_text,
        improve_csv_rows,
        render_batch,
        render_stats,
        stats_csv_row,
    )

    stats = bool(tasks) and tasks[0].kind == "stats"
    outcomes: list[Outcome] = []
    lines: list[str] = []
    csv_rows: list[dict[str, Any]] = []
    n, finished = len(tasks), 0
    if tasks and tasks[0].kind == "improve":
        from .progress import compile_note

        compile_note(console(), quiet)
    try:
        for outcome, now in in_order(runner.run(tasks), n):
            if now:
                finished += 1
                if not outcome.ok:
                    error(outcome.error or "")
                    if outcome.trace and debug:
                        sys.stderr.write(outcome.trace)
                elif not quiet and not stats:
                    note(f"[{finished}/{n}] {outcome.src} -> {outcome.dst}")
                continue
            outcomes.append(outcome)
            line = _dumps(outcome.json_line())
            if reports.json == "-":
                emit(line)
            elif reports.json:
                lines.append(line)
            if outcome.ok and stats:
                assert outcome.report is not None
                csv_rows.append(stats_csv_row(outcome.report))
            elif outcome.ok and outcome.report and "cycles" in outcome.report:
                csv_rows.extend(improve_csv_rows(outcome.report))
            elif not outcome.ok:
                csv_rows.append(
                    {"file": outcome.src, "output": outcome.dst, "error": outcome.error}
                )
    finally:
        runner.close()
    try:
        if reports.json and reports.json != "-":
            from .paths import write_text_atomic

            write_text_atomic(Path(reports.json), "".join(x + "\n" for x in lines))
        if reports.csv:
            fields = STATS_CSV_FIELDS if stats else IMPROVE_CSV_FIELDS
            _write_report(reports.csv, csv_text(fields, csv_rows))
        if reports.plot is not None:
            done = [o.src for o in outcomes if o.ok]
            title = f"{len(done)} meshes, pooled"
            if len(done) == 1:
                title = Path(done[0]).name
            write_plot(reports.plot, outcomes, title)
    except OdtError as err:
        bad_input(err)
    if quiet:
        pass
    elif stats:
        rows = [(o.src, o.after) for o in outcomes if o.ok]
        if rows and not (reports.json or reports.csv):
            render_stats(rows, console(), histogram=len(rows) <= 3)
    else:
        render_batch([_batch_row(o) for o in outcomes], console())
    return outcomes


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
        seconds = (outcome.report or {}).get("seconds")
        if isinstance(seconds, float):
            row["seconds"] = f"{seconds:.1f}"
    return row

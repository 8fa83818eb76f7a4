"""Run a catalog's tasks serially or on Dask, keep every finished entry, resume.

Each finished entry is written at once, atomically (temporary file and rename), to
``DIR/.entries/<input hash>.json`` by the process that gathers the results, so
workers need no shared folder and an interrupted run (Ctrl-C, a crash) leaves every
finished entry on disk and never a half-written report. When all tasks are done the
entries are put in task order and the report (report.json, index.html, junit.xml)
is written atomically by :func:`camval.report.writer.write_report`; its
``lenses[]`` entries carry their ``input_hash``, so ``resume=True`` keeps an entry
whose inputs are unchanged from the report or from ``.entries``.

On Dask a task whose worker dies is run again elsewhere (the scheduler's
``allowed-failures``, plus ``retries``). The entry does not depend on where or
when it ran: the seeds are in the task, numba's thread count does not change the
numbers, and the workers of a local cluster get the BLAS thread count of this
process, on which the calibration's covariance depends in its last bits (Dask's
nanny sets it to 1 by default). Workers of an existing cluster give the same bits
when started the same way, e.g. on a 2-core machine::

    dask scheduler --port 8786
    DASK_DISTRIBUTED__NANNY__PRE_SPAWN_ENVIRON__OPENBLAS_NUM_THREADS=2 \
    DASK_DISTRIBUTED__NANNY__PRE_SPAWN_ENVIRON__OMP_NUM_THREADS=2 NUMBA_NUM_THREADS=1 \
        dask worker tcp://HOST:8786 --nthreads 1 --nworkers 2
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from camval.errors import CamvalError
from camval.fileio import temporary_name
from camval.scale.progress import Progress
from camval.scale.tasks import INTERNAL_ERROR, Task, failed_entry, run_exit_code, run_task
from camval.verdicts import verdict_of

__all__ = [
    "ENTRIES_DIR",
    "CatalogRun",
    "ClusterError",
    "RunInterrupted",
    "run_catalog",
]

ENTRIES_DIR = ".entries"
# thread-pool variables whose value changes the numbers (BLAS reductions): a local
# cluster's workers get this process's values instead of Dask's default of 1
_BLAS_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
# their values when this module was first imported, before Dask's nanny writes its
# defaults into this process's environment (numpy's BLAS read them at its import)
_BLAS_ENV_AT_IMPORT = {name: os.environ.get(name) for name in _BLAS_THREAD_VARS}


class ClusterError(CamvalError, RuntimeError):
    """Dask is missing, or its scheduler cannot be reached."""


class RunInterrupted(CamvalError, KeyboardInterrupt):
    """The user stopped a run; the finished entries are kept for ``--resume``.

    Attributes
    ----------
    out_dir : Path
        The report folder, whose ``.entries`` holds the finished entries.
    finished : int
        Entries on disk.
    total : int
        Entries of the whole run.
    """

    def __init__(self, out_dir: Path, finished: int, total: int):
        self.out_dir = out_dir
        self.finished = finished
        self.total = total
        super().__init__(
            f"interrupted: {finished} of {total} entries finished and kept in "
            f"{out_dir / ENTRIES_DIR}; run again with --resume {out_dir} to finish"
        )


@dataclass(frozen=True)
class CatalogRun:
    """The outcome of :func:`run_catalog`.

    Attributes
    ----------
    report : dict
        The report document as written to ``report.json``.
    out_dir : Path
        The report folder.
    entries : list of dict
        The report's ``lenses[]`` entries, in task order.
    ran : list of str
        Input hashes of the tasks this run executed.
    kept : list of str
        Input hashes of the entries kept from an earlier run (``resume=True``).
    exit_code : int
        0 when every entry passed, else the most serious entry's
        (:func:`camval.scale.tasks.run_exit_code`): 4 an internal error, 2 a bad
        input, 1 a failed comparison, 3 an inconclusive one.
    """

    report: dict[str, Any]
    out_dir: Path
    entries: list[dict[str, Any]]
    ran: list[str]
    kept: list[str]
    exit_code: int


class _Comparison:
    def __init__(self, d: dict[str, Any]):
        self._d = d
        self.passed = bool(d["passed"])
        self.verdict = verdict_of(d)

    def as_dict(self) -> dict[str, Any]:
        return self._d


class _Entry:
    """A finished entry in the shape ``build_report`` reads (a LensValidation's)."""

    def __init__(self, d: dict[str, Any]):
        self._d = d
        self.lens = d["lens"]
        self.passed = bool(d["passed"])
        self.comparisons = [_Comparison(c) for c in d["comparisons"]]
        self.verdict = verdict_of(d)

    def as_dict(self) -> dict[str, Any]:
        return self._d


def _write_atomic(path: Path, text: str) -> None:
    tmp = temporary_name(path)  # made by open, with the umask
    try:
        with open(tmp, "x") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _load_finished(out_dir: Path) -> dict[str, dict[str, Any]]:
    """Entries with an input hash: report.json's, then .entries' (newer) over them."""
    found: dict[str, dict[str, Any]] = {}
    report = out_dir / "report.json"
    if report.is_file():
        try:
            doc = json.loads(report.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise CamvalError(f"{report}: cannot read the report to resume ({exc})") from None
        for entry in doc.get("lenses", []):
            if _keep(entry):
                found[entry["input_hash"]] = entry
    entries = out_dir / ENTRIES_DIR
    if entries.is_dir():
        for path in sorted(entries.glob("*.json")):
            try:
                entry = json.loads(path.read_text())
            except (OSError, json.JSONDecodeError):
                continue  # not one of ours, or damaged: run its task again
            if _keep(entry):
                found[entry["input_hash"]] = entry
    return found


def _keep(entry: Any) -> bool:
    """Whether --resume may keep an entry: ours, and not an internal error (run again)."""
    return (
        isinstance(entry, dict)
        and bool(entry.get("input_hash"))
        and entry.get("exit_code") != INTERNAL_ERROR
    )


def _worker_env(workers: int = 1) -> dict[str, str]:
    """Environment of a local cluster's workers: the cores shared out, this BLAS setup.

    Each of ``workers`` processes renders with ``cores // workers`` numba threads (at
    least one), so the workers together do not oversubscribe the cores; numba's
    thread count does not change the numbers. The BLAS thread count is this
    process's, which keeps the last bits of the covariance as a serial run has them.
    """
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        cores = os.cpu_count() or 1
    env = {
        "NUMBA_NUM_THREADS": str(max(1, cores // max(1, workers))),
        # idle BLAS threads sleep at once instead of spinning (2^4 cycles, OpenBLAS's
        # least) and leave the cores to the other workers; the numbers stay the same
        "OPENBLAS_THREAD_TIMEOUT": os.environ.get("OPENBLAS_THREAD_TIMEOUT", "4"),
        "OMP_WAIT_POLICY": os.environ.get("OMP_WAIT_POLICY", "PASSIVE"),
    }
    for name in _BLAS_THREAD_VARS:
        value = _BLAS_ENV_AT_IMPORT[name]
        env[name] = str(cores) if value is None else value
    return env


@contextlib.contextmanager
def _environment_kept() -> Iterator[None]:
    """Undo what starting a local cluster writes into this process's environment."""
    names = (*_BLAS_THREAD_VARS, "MALLOC_TRIM_THRESHOLD_")
    saved = {name: os.environ.get(name) for name in names}
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


@contextlib.contextmanager
def _dask_client(workers: int | None, scheduler: str | None) -> Iterator[Any]:
    try:
        import dask
        from distributed import Client, LocalCluster
    except ImportError:
        raise ClusterError(
            "--workers and --scheduler need Dask: pip install 'camval[dask]'"
        ) from None
    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise ClusterError(f"{scheduler}: cannot reach the Dask scheduler ({exc})") from None
        try:
            yield client
        finally:
            client.close()
        return
    assert workers is not None
    if workers < 1:
        raise CamvalError(f"--workers must be 1 or more, got {workers}")
    # Dask's nanny sets these in the workers (and in this process) by default: the
    # thread counts come from _worker_env instead, and a fixed MALLOC_TRIM_THRESHOLD_
    # turns off glibc's adaptive mmap threshold, which makes every large array a
    # fresh mmap (page faults: measured 1.4x slower tasks)
    unset = {
        f"distributed.nanny.pre-spawn-environ.{name}": None
        for name in (*_BLAS_THREAD_VARS, "MALLOC_TRIM_THRESHOLD_")
    }
    with _environment_kept(), dask.config.set(unset):
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            env=_worker_env(workers),
        )
        try:
            client = Client(cluster)
            try:
                yield client
            finally:
                client.close()
        finally:
            cluster.close()


def _run_serial(
    todo: Sequence[tuple[Task, str]], save: Callable[[dict[str, Any]], None], progress: Progress
) -> None:
    for task, task_hash in todo:
        progress.start(task.label)
        entry = run_task(task, task_hash)
        save(entry)
        progress.finish(task.label, entry["exit_code"])


def _run_dask(
    todo: Sequence[tuple[Task, str]],
    save: Callable[[dict[str, Any]], None],
    progress: Progress,
    client: Any,
    retries: int,
) -> None:
    from distributed import as_completed

    futures = [
        client.submit(run_task, task, h, key=f"camval-{k}-{h[:16]}", retries=retries)
        for k, (task, h) in enumerate(todo)
    ]
    by_key = {f.key: item for f, item in zip(futures, todo, strict=True)}
    pending = as_completed(futures)
    asked = 0.0
    try:
        while not pending.is_empty():
            batch = pending.next_batch(block=False)
            for future in batch:
                task, task_hash = by_key[future.key]
                if future.status == "finished":
                    entry = future.result()
                else:  # lost: every worker that ran it died (KilledWorker), or it was cancelled
                    lost = (
                        future.exception()
                        if future.status == "error"
                        else RuntimeError(f"the task was {future.status}")
                    )
                    entry = failed_entry(task, lost, task_hash)
                save(entry)
                progress.finish(task.label, entry["exit_code"])
            if not batch:
                if time.monotonic() - asked >= 0.5:
                    # the tasks the workers are processing now (the scheduler's view)
                    asked = time.monotonic()
                    busy = client.processing()
                    progress.set_running(sum(k in by_key for keys in busy.values() for k in keys))
                progress.tick()
                time.sleep(0.1)
    except BaseException:
        client.cancel(futures)
        raise


def run_catalog(
    tasks: Sequence[Task],
    out_dir: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    kind: str = "validate",
    command: list[str] | None = None,
    progress: bool | Progress = True,
    retries: int = 2,
) -> CatalogRun:
    """Run every task, keep each finished entry, and write one report.

    Parameters
    ----------
    tasks : sequence of Task
        From :func:`camval.scale.tasks.expand_tasks`.
    out_dir : str or Path
        The report folder; finished entries go to ``out_dir/.entries`` as they come.
    workers : int, optional
        Start a local Dask cluster of this many worker processes (one thread each).
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://HOST:PORT``). Its workers must
        read the same lens files (shared paths or shipped names). Neither
        ``workers`` nor ``scheduler``: run in this process, one task after another.
    resume : bool
        Keep the entries in ``out_dir`` (report.json or ``.entries``) whose input
        hash equals a task's; run only the others. False: start afresh (an old
        ``.entries`` is removed; the old report stays until the new one replaces it).
    kind : str
        The report's ``kind``.
    command : list of str, optional
        The command line recorded in the report.
    progress : bool or Progress
        Show progress on stderr (a live line on a terminal), or the Progress to use.
    retries : int
        Dask's retries of a task that failed on its worker.

    Returns
    -------
    CatalogRun

    Raises
    ------
    RunInterrupted
        On Ctrl-C, after the finished entries are safe on disk.
    CamvalError
        If no entry could run (every one a bad input): the first entry's message, and
        no report is written.
    ClusterError
        If Dask is missing or the scheduler cannot be reached.
        Also if both ``workers`` and ``scheduler`` are given, or nothing is to run.
    """
    if workers is not None and scheduler is not None:
        raise CamvalError("give --workers or --scheduler, not both")
    if not tasks:
        raise CamvalError("nothing to run: no lens given")
    plan = _plan_run(tasks, Path(out_dir), resume=resume)
    _execute(plan, progress, workers=workers, scheduler=scheduler, retries=retries)
    return _write_run_report(plan, resume=resume, kind=kind, command=command)


@dataclass(frozen=True)
class _Plan:
    """What a catalog run has to do, and the entries it has so far.

    Attributes
    ----------
    out_dir : Path
        The report folder.
    hashes : list of str
        Input hash of every task, in task order (a repeated task repeats its hash).
    kept : list of str
        Input hashes of the entries kept from an earlier run, sorted.
    todo : list of (Task, str)
        The tasks to run and their hashes, one per input hash, in task order.
    results : dict
        Entries by input hash: the kept ones, then each as :meth:`save` stores it.
    """

    out_dir: Path
    hashes: list[str]
    kept: list[str]
    todo: list[tuple[Task, str]]
    results: dict[str, dict[str, Any]]

    @property
    def entries_dir(self) -> Path:
        """The folder of the finished entries, ``out_dir/.entries``."""
        return self.out_dir / ENTRIES_DIR

    def save(self, entry: dict[str, Any]) -> None:
        """Write a finished entry to :attr:`entries_dir` at once, atomically, and keep it."""
        self.entries_dir.mkdir(parents=True, exist_ok=True)
        _write_atomic(
            self.entries_dir / f"{entry['input_hash']}.json",
            json.dumps(entry, allow_nan=False) + "\n",
        )
        self.results[entry["input_hash"]] = entry


def _plan_run(tasks: Sequence[Task], out: Path, *, resume: bool) -> _Plan:
    """Keep the finished entries of ``out`` (``resume``) or remove them; list what to run.

    Raises
    ------
    CamvalError
        ``resume`` and the report in ``out`` cannot be read.
    """
    entries_dir = out / ENTRIES_DIR
    finished = _load_finished(out) if resume else {}
    if not resume and entries_dir.exists():
        shutil.rmtree(entries_dir)
    hashes = [t.input_hash for t in tasks]
    kept = sorted({h for h in hashes if h in finished})
    todo: list[tuple[Task, str]] = []
    seen: set[str] = set()
    for task, h in zip(tasks, hashes, strict=True):
        if h not in finished and h not in seen:
            seen.add(h)
            todo.append((task, h))
    return _Plan(out, hashes, kept, todo, {h: finished[h] for h in kept})


def _execute(
    plan: _Plan,
    progress: bool | Progress,
    *,
    workers: int | None,
    scheduler: str | None,
    retries: int,
) -> None:
    """Run the plan's tasks in this process or on Dask, saving each entry as it finishes.

    Raises
    ------
    RunInterrupted
        On Ctrl-C, after the finished entries are safe on disk.
    ClusterError
        If Dask is missing or the scheduler cannot be reached.
    """
    if isinstance(progress, Progress):
        bar = progress
    else:
        bar = Progress(len(plan.todo), skipped=len(plan.kept), enabled=progress)
    try:
        if plan.todo:
            if workers is None and scheduler is None:
                _run_serial(plan.todo, plan.save, bar)
            else:
                with _dask_client(workers, scheduler) as client:
                    _run_dask(plan.todo, plan.save, bar, client, retries)
    except KeyboardInterrupt:
        bar.close()
        done = sum(h in plan.results for h in set(plan.hashes))
        raise RunInterrupted(plan.out_dir, done, len(set(plan.hashes))) from None
    bar.close()


def _write_run_report(
    plan: _Plan, *, resume: bool, kind: str, command: list[str] | None
) -> CatalogRun:
    """Put the entries in task order and write the report (not when none could run).

    Raises
    ------
    CamvalError
        Every entry is a bad input: the first entry's message.
    """
    from camval.report.writer import build_report, write_report

    out = plan.out_dir
    entries = [plan.results[h] for h in plan.hashes]
    if all(e.get("exit_code") == 2 for e in entries):
        # nothing could run (a usage error, or the one lens given is bad): as a single
        # validate, an error and no report, so an earlier report is not replaced
        if not resume:
            shutil.rmtree(plan.entries_dir, ignore_errors=True)
            with contextlib.suppress(OSError):
                out.rmdir()  # only if this run created it and left it empty
        first = entries[0]["error"]["message"]
        more = f" (and {len(entries) - 1} more entries could not run)" if len(entries) > 1 else ""
        raise CamvalError(first + more)
    report = build_report([_Entry(e) for e in entries], command=command, kind=kind)
    write_report(report, out)
    codes = [int(e.get("exit_code", 0 if e["passed"] else 1)) for e in entries]
    exit_code = run_exit_code(codes)
    return CatalogRun(
        report=report,
        out_dir=out,
        entries=entries,
        ran=[h for _, h in plan.todo],
        kept=plan.kept,
        exit_code=exit_code,
    )

"""The unit of work of a catalog run: one lens at one setting, and its input hash.

A :class:`Task` names a lens (a shipped name or a file), the keyword arguments of
:func:`camval.validate.run.validate` (or :func:`~camval.validate.run.check_model`)
and the swept settings that make it one entry of a sweep. :func:`run_task` runs it
and returns the report entry as plain JSON data, never raising for a bad input: a
lens that cannot be read becomes an entry with ``exit_code`` 2, so it fails alone.
Tasks are plain data, so they travel to Dask workers by pickle.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import socket
import time
import traceback
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal

from camval.errors import CamvalError

__all__ = [
    "INTERNAL_ERROR",
    "Task",
    "TaskKind",
    "expand_tasks",
    "failed_entry",
    "input_hash",
    "parse_number_list",
    "run_exit_code",
    "run_task",
]

TaskKind = Literal["validate", "check-model"]

INTERNAL_ERROR = 4
"""Exit code of an entry whose task raised something that is not a user's error."""
# the run's exit code is its entries' most serious: an internal error, a bad input,
# a failed comparison, an inconclusive one, then all passed
_SERIOUSNESS = (INTERNAL_ERROR, 2, 1, 3, 0)


def run_exit_code(codes: Sequence[int]) -> int:
    """Return the exit code of a run from its entries' (the most serious; 0 for none)."""
    return next((c for c in _SERIOUSNESS if c in codes), 0)


# report-entry keys this package adds (the entry of LensValidation.as_dict() keeps
# its own): ``label``, ``sweep``, ``input_hash``, ``exit_code``, ``error`` and
# ``run`` (where, when and how long: the only key that differs between runs)
_LENS_SUFFIXES = (".toml", ".dat", ".zmx")


@dataclass(frozen=True)
class Task:
    """One lens at one setting: the unit of work that a worker runs.

    Attributes
    ----------
    kind : {"validate", "check-model"}
        Which function runs it.
    lens : str
        Shipped lens name or lens file path, as the user gave it.
    options : dict
        Keyword arguments of ``validate`` or ``check_model`` (plain data: numbers,
        strings, tuples, None).
    label : str
        The entry's name in the report: the lens, and the swept settings.
    sweep : dict
        The swept settings of this entry (``f_number``, ``focus_mm``, ``claimed``);
        empty for a plain run.
    claimed : str or None
        The claimed camera model file of a ``check-model`` task.
    """

    kind: TaskKind
    lens: str
    options: dict[str, Any] = field(hash=False)
    label: str = ""
    sweep: dict[str, Any] = field(default_factory=dict, hash=False)
    claimed: str | None = None

    @property
    def input_hash(self) -> str:
        """The sha256 of everything that determines the entry (see :func:`input_hash`)."""
        return input_hash(self)


def _file_sha256(path: str | Path | None) -> str | None:
    if path is None:
        return None
    p = Path(path)
    if not p.is_file():
        return None
    return hashlib.sha256(p.read_bytes()).hexdigest()


def _lens_sha256(lens: str) -> str | None:
    """sha256 of the lens file a name or path resolves to; None where none does."""
    from camval.optics.library import resolve_lens_path

    try:
        return _file_sha256(resolve_lens_path(lens))
    except CamvalError:
        return None


def _target_sha256(target: Any) -> list[str | None] | None:
    """sha256 of the target file(s) a validate task renders, as ``load_target`` finds them.

    A path, or a shipped target's file; ``"auto"`` stands for the shipped boards it
    chooses from. None where the task names no target (``check-model``).
    """
    if target is None:
        return None
    from camval.resources import data_dir
    from camval.validate.board_scene import AUTO_TARGETS

    out = []
    for name in AUTO_TARGETS if target == "auto" else (target,):
        path = Path(name)
        if not path.is_file():
            try:
                path = data_dir("synthetic_targets") / f"{name}.toml"
            except FileNotFoundError:
                out.append(None)
                continue
        out.append(_file_sha256(path))
    return out


def _jsonable(value: Any) -> Any:
    """Options as canonical JSON data (tuples to lists, non-finite floats to strings)."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in sorted(value.items())}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    if isinstance(value, Path):
        return str(value)
    return value


def _all_options(task: Task) -> dict[str, Any]:
    """Return the task's options with every default of its function filled in."""
    import inspect

    from camval.validate.run import check_model, validate

    func = validate if task.kind == "validate" else check_model
    full = {
        name: q.default
        for name, q in inspect.signature(func).parameters.items()
        if q.kind is inspect.Parameter.KEYWORD_ONLY and name != "progress"
    }
    return full | task.options


def input_hash(task: Task) -> str:
    """Return the hex sha256 of a task's inputs.

    The hash covers the camval version, the kind of task, the lens argument and the
    sha256 of the lens file, every option (defaults filled in, so an option given
    at its default value hashes as one left out), the entry's label, and the sha256
    of the files the options name (``tolerances``, the ``target`` board, shipped or a
    path, and the claimed model). Two runs with equal hashes give the same entry, so
    ``--resume`` may keep it.

    Parameters
    ----------
    task : Task

    Returns
    -------
    str
        64 hex digits.
    """
    from camval import __version__

    options = _all_options(task)
    doc = {
        "camval_version": __version__,
        "kind": task.kind,
        "lens": task.lens,
        "lens_sha256": _lens_sha256(task.lens),
        "options": _jsonable(options),
        "tolerances_sha256": _file_sha256(task.options.get("tolerances")),
        "target_sha256": _target_sha256(options.get("target")),
        "claimed": task.claimed,
        "claimed_sha256": _file_sha256(task.claimed),
        "label": task.label,
    }
    text = json.dumps(doc, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def parse_number_list(text: str, *, name: str = "value") -> list[float]:
    """Parse ``"2.8,4,8"`` or ``"1000,inf"`` into floats.

    Parameters
    ----------
    text : str
        Comma-separated numbers; ``inf`` is allowed.
    name : str
        The option, for the error message.

    Returns
    -------
    list of float
        At least one value, in the given order, duplicates removed.

    Raises
    ------
    CamvalError
        If an item is not a number.
    """
    out: list[float] = []
    for item in text.split(","):
        try:
            value = float(item.strip())
        except ValueError:
            raise CamvalError(
                f"{name}: {item.strip()!r} is not a number (give one, or a comma-separated list "
                f"such as 2.8,4,8)"
            ) from None
        if math.isnan(value):
            raise CamvalError(f"{name}: nan is not a setting")
        if value not in out:
            out.append(value)
    if not out:
        raise CamvalError(f"{name}: give at least one number")
    return out


def _lens_label(lens: str) -> str:
    return Path(lens).name if lens.lower().endswith(_LENS_SUFFIXES) else lens


def _setting_text(key: str, value: Any) -> str:
    if key == "f_number":
        return "f/default" if value is None else f"f/{value:g}"
    if key == "focus_mm":
        if value is None:
            return "focus default"
        return "focus inf" if math.isinf(value) else f"focus {value:g} mm"
    return f"{key} {Path(value).name}"


def expand_tasks(
    lenses: Sequence[str],
    *,
    kind: TaskKind = "validate",
    f_numbers: Sequence[float | None] = (None,),
    focus_mms: Sequence[float | None] = (None,),
    claimed: Sequence[str] | None = None,
    options: dict[str, Any] | None = None,
) -> list[Task]:
    """Return one task per lens and combination of the swept settings.

    Parameters
    ----------
    lenses : sequence of str
        Shipped lens names or lens file paths (folders already expanded).
    kind : {"validate", "check-model"}
    f_numbers, focus_mms : sequence of float or None
        The f-numbers and focus distances (mm, ``inf`` for infinity) to sweep; one
        value each (the default) gives one task per lens, labelled by the lens alone,
        exactly as a run without a sweep.
    claimed : sequence of str, optional
        The claimed camera models (``check-model``): one task per model.
    options : dict, optional
        The other keyword arguments of ``validate`` or ``check_model``.

    Returns
    -------
    list of Task
        In the order lens, claimed model, f-number, focus distance.

    Raises
    ------
    CamvalError
        If no lens is given, or a check-model run has no claimed model.
    """
    if not lenses:
        raise CamvalError("give at least one lens")
    if kind == "check-model" and not claimed:
        raise CamvalError("check-model needs a claimed camera model (--claimed)")
    models: Sequence[str | None] = claimed if kind == "check-model" and claimed else (None,)
    swept = {
        "claimed": len(models) > 1,
        "f_number": len(f_numbers) > 1,
        "focus_mm": len(focus_mms) > 1,
    }
    tasks = []
    for lens, model, f_number, focus_mm in itertools.product(lenses, models, f_numbers, focus_mms):
        values = {"claimed": model, "f_number": f_number, "focus_mm": focus_mm}
        sweep = {k: v for k, v in values.items() if swept[k]}
        label = " ".join([_lens_label(lens), *(_setting_text(k, v) for k, v in sweep.items())])
        opts = dict(options or {}, f_number=f_number, focus_mm=focus_mm)
        tasks.append(Task(kind, lens, opts, label, sweep, model))
    return tasks


def _error_entry(task: Task, exc: BaseException, code: int) -> dict[str, Any]:
    """Return the entry of a task that could not run (schema-valid: one comparison)."""
    from camval.optics.library import resolve_lens_path

    try:
        path: str | None = str(resolve_lens_path(task.lens))
    except CamvalError:
        path = None
    message = str(exc) or type(exc).__name__
    return {
        "lens": _lens_label(task.lens),
        "verdict": "fail",
        "passed": False,
        "settings": {
            # no "path": the report page draws the lens of a path, and this one fails
            "lens": {"name": _lens_label(task.lens), "file": path, "sha256": _file_sha256(path)},
            "tolerances": {},
        },
        "comparisons": [
            {
                "name": "input_error" if code == 2 else "internal_error",
                "value": None,
                "tolerance": 0.0,
                "unit": "",
                "verdict": "fail",
                "sigma": None,
                "passed": False,
                "detail": message,
                "noise_sigma": None,
            }
        ],
        "data": {},
        "error": {
            "type": type(exc).__name__,
            "message": message,
            **({} if code == 2 else {"traceback": "".join(traceback.format_exception(exc))}),
        },
    }


def _finish(
    entry: dict[str, Any], task: Task, task_hash: str | None, code: int, t0: float
) -> dict[str, Any]:
    """Add this package's keys to an entry and return it as plain JSON data."""
    from camval.report.writer import _plain

    entry.update(
        {
            "label": task.label,
            "sweep": _plain(dict(task.sweep)),
            "input_hash": task.input_hash if task_hash is None else task_hash,
            "exit_code": code,
            "run": {
                "elapsed_s": time.perf_counter() - t0,
                "finished": datetime.now(UTC).isoformat(timespec="milliseconds"),
                "host": socket.gethostname(),
                "pid": os.getpid(),
            },
        }
    )
    # the entry as report.json will hold it: what a worker returns and what the
    # serial loop keeps are the same JSON
    result: dict[str, Any] = json.loads(json.dumps(entry, allow_nan=False))
    return result


def failed_entry(task: Task, exc: BaseException, task_hash: str | None = None) -> dict[str, Any]:
    """Return the entry of a task that its executor lost (exit code 4, an internal error).

    For a task that never returned, e.g. one whose every worker died running it
    (Dask's ``KilledWorker``), so that the run still gives every entry.

    Parameters
    ----------
    task : Task
    exc : BaseException
        What the executor raised.
    task_hash : str, optional
        The task's :func:`input_hash`.

    Returns
    -------
    dict
        An entry as :func:`run_task` returns for an internal error.
    """
    return _finish(
        _error_entry(task, exc, INTERNAL_ERROR),
        task,
        task_hash,
        INTERNAL_ERROR,
        time.perf_counter(),
    )


def run_task(task: Task, task_hash: str | None = None) -> dict[str, Any]:
    """Run one task and return its report entry as plain JSON data.

    Parameters
    ----------
    task : Task
    task_hash : str, optional
        Its :func:`input_hash`, as the caller computed it (default: computed here).

    Returns
    -------
    dict
        ``LensValidation.as_dict()`` (numpy values made plain, non-finite floats
        None) with ``label``, ``sweep``, ``input_hash``, ``exit_code`` (0 passed,
        1 failed, 2 bad input, 3 inconclusive, 4 internal error) and ``run`` (``elapsed_s``,
        ``finished``, ``host``, ``pid``) added. A task that raises gives an entry
        with ``error`` and one failed comparison named ``input_error`` (a
        :class:`~camval.errors.CamvalError`, exit code 2) or ``internal_error``.
    """
    from camval.report.writer import _plain
    from camval.validate.run import check_model, validate

    t0 = time.perf_counter()
    try:
        if task.kind == "validate":
            result = validate(task.lens, **task.options)
        else:
            if task.claimed is None:
                raise CamvalError(f"{task.label}: check-model needs a claimed camera model")
            result = check_model(task.lens, task.claimed, **task.options)
        entry = _plain(result.as_dict())
        code = result.exit_code
    except CamvalError as exc:
        entry, code = _error_entry(task, exc, 2), 2
    except Exception as exc:
        entry, code = _error_entry(task, exc, INTERNAL_ERROR), INTERNAL_ERROR
    return _finish(entry, task, task_hash, code, t0)

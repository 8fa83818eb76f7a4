"""Lens catalogs at scale (issue 17): sweeps, Dask clusters, lost workers, resume."""

from __future__ import annotations

import io
import json
import math
import os
import shutil
import signal
import threading
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from camval.cli import main
from camval.errors import CamvalError
from camval.scale import (
    ENTRIES_DIR,
    Progress,
    RunInterrupted,
    expand_tasks,
    failed_entry,
    parse_number_list,
    run_catalog,
)
from camval.scale import runner as runner_mod
from camval.verdicts import EXIT_CODES

SCHEMA = Path(__file__).resolve().parents[2] / "camval" / "report" / "schema.json"

# tiny settings: about 4 s a lens on one core; these three lenses raise no warning
# at this size (the test suite turns warnings into errors in this process only,
# which would make serial and cluster entries differ)
LENSES = ["achromat.100mm", "telephoto.250mm", "singlet.bk7"]
# the exit codes of a verdict; a bad lens or an internal error has others
VERDICT_CODES = set(EXIT_CODES.values())
TINY = {"size": (320, 240), "pixel_um": 80.0, "poses": 6, "spp": 4}
TINY_ARGS = ["--size", "320x240", "--pixel-um", "80", "--poses", "6", "--spp", "4"]


def _bad_lens(folder: Path) -> str:
    bad = folder / "bad.toml"
    bad.write_text('units = "mm"\n[[surface]]\nradius = 10\nsemi_diameter = 20\nstop = true\n')
    return str(bad)


def _strip(x):
    """Drop what may differ between runs: where and when (``run``) and timings."""
    if isinstance(x, dict):
        return {
            k: _strip(v) for k, v in x.items() if k != "run" and not k.endswith(("seconds", "_s"))
        }
    if isinstance(x, list):
        return [_strip(v) for v in x]
    return x


def _differences(a, b, path=""):
    """Paths at which two JSON documents differ (for a readable assertion)."""
    if type(a) is not type(b):
        return [f"{path}: {a!r:.60} != {b!r:.60}"]
    if isinstance(a, dict):
        return [
            d
            for k in sorted(set(a) | set(b))
            for d in _differences(a.get(k), b.get(k), f"{path}/{k}")
        ]
    if isinstance(a, list):
        if len(a) != len(b):
            return [f"{path}: {len(a)} items != {len(b)}"]
        return [
            d
            for k, (u, v) in enumerate(zip(a, b, strict=True))
            for d in _differences(u, v, f"{path}[{k}]")
        ]
    return [] if a == b else [f"{path}: {a!r:.60} != {b!r:.60}"]


@pytest.fixture(scope="module")
def catalog(tmp_path_factory):
    """Three good lenses and a bad one, run serially in this process."""
    folder = tmp_path_factory.mktemp("catalog")
    lenses = [*LENSES, _bad_lens(folder)]
    tasks = expand_tasks(lenses, f_numbers=[8.0], options=TINY)
    run = run_catalog(tasks, folder / "serial", command=["test"], progress=False)
    return lenses, tasks, run


@pytest.mark.slow
def test_serial_report_and_a_bad_lens_fails_alone(catalog):
    jsonschema = pytest.importorskip("jsonschema")
    *_, run = catalog
    assert [e["label"] for e in run.entries] == [*LENSES, "bad.toml"]
    good, bad = run.entries[:3], run.entries[3]
    for e in good:
        # a verdict (pass, fail or inconclusive), not an error
        assert e["exit_code"] in VERDICT_CODES and "error" not in e
        assert len(e["comparisons"]) >= 8 and e["input_hash"] == e["input_hash"].lower()
    assert bad["exit_code"] == 2 and not bad["passed"]
    assert "at least two surfaces" in bad["error"]["message"]
    assert bad["comparisons"][0]["name"] == "input_error"
    assert run.exit_code == 2
    doc = json.loads((run.out_dir / "report.json").read_text())
    jsonschema.validate(doc, json.loads(SCHEMA.read_text()))
    # the existing keys stay; the new ones are added
    assert {"lens", "passed", "settings", "comparisons", "data"} <= set(doc["lenses"][0])
    assert {"label", "sweep", "input_hash", "exit_code", "run"} <= set(doc["lenses"][0])
    # a finished run keeps its entries in report.json, not in .entries
    assert not (run.out_dir / ENTRIES_DIR).exists()
    suites = ET.parse(run.out_dir / "junit.xml").getroot().findall("testsuite")
    assert len(suites) == 4 and suites[3].get("failures") == "1"
    page = (run.out_dir / "index.html").read_text()
    assert "Catalog index" in page and page.count("<a href='#entry-") == 4
    assert all(f"id='entry-{k}'" in page for k in range(1, 5))


@pytest.mark.slow
def test_local_cluster_equals_serial(catalog, tmp_path, capsys):
    lenses, _, serial = catalog
    out = tmp_path / "cluster"
    code = main(["validate", *lenses, *TINY_ARGS, "--workers", "2", "-o", str(out)])
    assert code == 2
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err and "camval: error: bad.toml" in captured.err
    doc = json.loads((out / "report.json").read_text())
    assert _differences(_strip(doc["lenses"]), _strip(serial.entries)) == []
    assert doc["comparisons"] == serial.report["comparisons"]
    # every entry ran in a worker process, not in this one
    assert {e["run"]["pid"] for e in doc["lenses"]}.isdisjoint({os.getpid()})


@pytest.mark.slow
def test_a_killed_worker_loses_nothing(catalog, tmp_path):
    """A worker killed while it runs a task: the task runs again elsewhere, nothing is lost.

    The kill comes at a point the test controls, not after a guessed time: every worker
    holds the first task that starts anywhere (it creates a file exclusively, writes
    its pid and the lens there, and waits) until the test has killed that worker, so
    the task is certainly running in it when it dies.
    """
    import distributed

    _, tasks, serial = catalog
    tasks = tasks[:3]
    out = tmp_path / "killed"
    held = tmp_path / "held"

    def hold_the_first_task(path):
        # runs in each worker (pickled by value): the first validate to start anywhere
        # waits until its process is killed; every later one runs as usual
        import os
        import time

        import camval.validate.run as run

        original = run.validate

        def validate(lens, **options):
            try:
                fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                return original(lens, **options)
            os.write(fd, f"{os.getpid()} {lens}\n".encode())
            os.close(fd)
            time.sleep(600)  # killed long before; the cluster's close ends it otherwise
            return original(lens, **options)

        run.validate = validate

    with (
        distributed.LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            env=runner_mod._worker_env(2),
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        client.wait_for_workers(2)
        client.run(hold_the_first_task, str(held))
        workers = set(client.run(os.getpid).values())
        result = {}

        def go():
            result["run"] = run_catalog(
                tasks, out, scheduler=cluster.scheduler_address, progress=False
            )

        thread = threading.Thread(target=go)
        thread.start()
        deadline = time.monotonic() + 120
        while not (held.is_file() and held.read_text().endswith("\n")):
            assert time.monotonic() < deadline, "no task started"
            time.sleep(0.05)
        pid_text, lens = held.read_text().split()
        pid = int(pid_text)
        assert pid in workers
        os.kill(pid, signal.SIGKILL)
        thread.join(timeout=180)
        assert not thread.is_alive()
    run = result["run"]
    assert [e["label"] for e in run.entries] == LENSES
    assert _differences(_strip(run.entries), _strip(serial.entries[:3])) == []
    # the killed worker's task was run again, by another process, to the same entry
    entry = run.entries[LENSES.index(lens)]
    assert entry["exit_code"] in VERDICT_CODES and entry["run"]["pid"] not in (pid, os.getpid())


def test_one_bad_lens_alone_is_an_error_as_before(tmp_path, capsys):
    out = tmp_path / "nothing"
    assert main(["validate", _bad_lens(tmp_path), *TINY_ARGS, "-o", str(out)]) == 2
    err = capsys.readouterr().err
    # as before: one error line (no progress: stderr is not a terminal here)
    assert err.startswith("camval: error: ") and len(err.splitlines()) == 1
    assert "at least two surfaces" in err and "Traceback" not in err
    assert not out.exists()  # no report, as when validate raised


@pytest.mark.slow
def test_resume_keeps_finished_entries(catalog, tmp_path):
    _, tasks, serial = catalog
    out = tmp_path / "resume"
    shutil.copytree(serial.out_dir, out)
    run = run_catalog(tasks, out, resume=True, progress=False)
    assert run.ran == [] and len(run.kept) == 4
    # kept as they were: the same finish time, the same numbers
    assert run.entries == serial.entries


def _fake_entry(task, h, calls):
    calls.append(task.label)
    return {
        "lens": task.lens,
        "passed": True,
        "settings": {"lens": {"name": task.lens}, "tolerances": {}},
        "comparisons": [
            {"name": "x", "value": 1.0, "tolerance": 2.0, "unit": "px", "passed": True}
        ],
        "data": {},
        "label": task.label,
        "sweep": {},
        "input_hash": h,
        "exit_code": 0,
        "run": {"n": len(calls)},
    }


def test_ctrl_c_keeps_finished_entries_and_resume_runs_only_the_rest(tmp_path, monkeypatch):
    tasks = expand_tasks(["achromat.100mm"], f_numbers=[2.8, 4, 8], options=TINY)
    calls: list[str] = []

    def interrupted(task, h):
        if len(calls) == 2:
            raise KeyboardInterrupt
        return _fake_entry(task, h, calls)

    monkeypatch.setattr(runner_mod, "run_task", interrupted)
    out = tmp_path / "run"
    with pytest.raises(RunInterrupted, match="2 of 3 entries finished") as info:
        run_catalog(tasks, out, progress=False)
    assert isinstance(info.value, CamvalError)
    # the finished entries are on disk, whole; no report was written
    files = sorted((out / ENTRIES_DIR).glob("*.json"))
    assert len(files) == 2 and not (out / "report.json").exists()
    assert {json.loads(f.read_text())["label"] for f in files} == {
        "achromat.100mm f/2.8",
        "achromat.100mm f/4",
    }
    assert not list((out / ENTRIES_DIR).glob(".*"))  # no temporary file left

    calls.clear()
    monkeypatch.setattr(runner_mod, "run_task", lambda t, h: _fake_entry(t, h, calls))
    run = run_catalog(tasks, out, resume=True, progress=False)
    assert calls == ["achromat.100mm f/8"]
    assert len(run.ran) == 1 and len(run.kept) == 2
    assert [e["label"] for e in run.entries] == [t.label for t in tasks]
    # changed inputs (another seed) are run again; without --resume everything is
    calls.clear()
    other = expand_tasks(["achromat.100mm"], f_numbers=[2.8, 4, 8], options=TINY | {"seed": 1})
    run_catalog(other, out, resume=True, progress=False)
    assert len(calls) == 3
    calls.clear()
    run_catalog(other, out, progress=False)
    assert len(calls) == 3


def test_a_lost_task_is_an_entry_and_resume_runs_it_again(tmp_path, monkeypatch):
    (task,) = expand_tasks(["singlet.bk7"], options=TINY)
    try:
        raise RuntimeError("worker died three times")
    except RuntimeError as exc:
        lost = failed_entry(task, exc, task.input_hash)
    assert lost["exit_code"] == 4 and not lost["passed"]
    assert lost["comparisons"][0]["name"] == "internal_error"
    assert "worker died" in lost["error"]["traceback"]
    monkeypatch.setattr(runner_mod, "run_task", lambda t, h: lost)
    out = tmp_path / "lost"
    assert run_catalog([task], out, progress=False).exit_code == 4
    calls: list[str] = []
    monkeypatch.setattr(runner_mod, "run_task", lambda t, h: _fake_entry(t, h, calls))
    run = run_catalog([task], out, resume=True, progress=False)
    assert calls == ["singlet.bk7"] and run.exit_code == 0


def test_sweeps_expand_and_a_single_value_stays_as_today():
    tasks = expand_tasks(["dgauss.50mm"], f_numbers=[2.8, 4, 8], focus_mms=[1000.0, math.inf])
    assert [t.label for t in tasks] == [
        "dgauss.50mm f/2.8 focus 1000 mm",
        "dgauss.50mm f/2.8 focus inf",
        "dgauss.50mm f/4 focus 1000 mm",
        "dgauss.50mm f/4 focus inf",
        "dgauss.50mm f/8 focus 1000 mm",
        "dgauss.50mm f/8 focus inf",
    ]
    assert tasks[1].sweep == {"f_number": 2.8, "focus_mm": math.inf}
    assert len({t.input_hash for t in tasks}) == 6
    (one,) = expand_tasks(["dgauss.50mm"], f_numbers=[8.0], options={"seed": 0})
    assert one.label == "dgauss.50mm" and one.sweep == {}
    assert one.options == {"seed": 0, "f_number": 8.0, "focus_mm": None}
    assert parse_number_list("2.8,4,8") == [2.8, 4.0, 8.0]
    assert parse_number_list("1000, inf") == [1000.0, math.inf]
    with pytest.raises(CamvalError, match="'x' is not a number"):
        parse_number_list("2.8,x")


def test_input_hash_follows_the_lens_file(tmp_path):
    lens = tmp_path / "l.toml"
    shutil.copy(Path(__file__).resolve().parents[2] / "lenses" / "singlet.bk7.toml", lens)
    (a,) = expand_tasks([str(lens)], options=TINY)
    before = a.input_hash
    lens.write_text(lens.read_text() + "\n# edited\n")
    assert a.input_hash != before


def test_cli_flags(capsys):
    with pytest.raises(SystemExit):
        main(["validate", "dgauss.50mm", "--workers", "2", "--scheduler", "tcp://x:1"])
    assert "not allowed with" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["validate", "dgauss.50mm", "--f-number", "2.8,fast"])
    assert "'fast' is not a number" in capsys.readouterr().err


def test_check_model_over_many_claimed_models(tmp_path, capsys):
    paths = [
        _claimed_yaml(tmp_path / f"claimed{k}.yaml", fx) for k, fx in enumerate((2600.0, 2540.0))
    ]
    out = tmp_path / "cm"
    args = ["check-model", "--claimed", paths[0], "dgauss.50mm", "--claimed", paths[1]]
    args += ["--pixel-um", "20"]
    code = main([*args, "--json", "-o", str(out)])
    doc = json.loads(capsys.readouterr().out)
    assert [e["label"] for e in doc["entries"]] == [
        "dgauss.50mm claimed claimed0.yaml",
        "dgauss.50mm claimed claimed1.yaml",
    ]
    assert code == max(e["exit_code"] for e in doc["entries"])
    report = json.loads((out / "report.json").read_text())
    assert report["kind"] == "check-model" and len(report["lenses"]) == 2


def test_progress_counts_and_time_left():
    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    stream = Terminal()
    bar = Progress(4, skipped=1, stream=stream)
    bar.start("a")
    bar.finish("a", 0)
    bar.finish("b", 2)
    assert bar.status() == "0 running, 1 failed, 1 kept"
    assert bar.eta_s() is not None
    bar.close()
    text = stream.getvalue()
    assert "validating" in text and "1 kept" in text
    # not a terminal (a pipe, a log, CI): nothing at all
    log = io.StringIO()
    quiet = Progress(2, stream=log)
    quiet.start("a")
    quiet.finish("a", 0)
    quiet.close()
    assert log.getvalue() == ""


def test_sweep_entries_are_their_own_junit_suites_and_sections():
    from camval.report.writer import render_html, render_junit

    def entry(label):
        comp = {
            "name": "focal_length_fx",
            "value": 0.1,
            "tolerance": 0.5,
            "unit": "%",
            "passed": True,
        }
        return {
            "lens": "dgauss.50mm",
            "label": label,
            "passed": True,
            "settings": {},
            "comparisons": [comp],
            "data": {},
        }

    labels = ["dgauss.50mm f/2.8", "dgauss.50mm f/8"]
    report = {
        "kind": "validate",
        "passed": True,
        "camval_version": "test",
        "created": "now",
        "command": ["camval"],
        "comparisons": [],
        "lenses": [entry(k) for k in labels],
    }
    suites = ET.fromstring(render_junit(report)).findall("testsuite")
    assert [s.get("name") for s in suites] == labels
    html = render_html(report)
    assert all(f"<h2>{k}: " in html for k in labels)


def _keyword_options(kind):
    import inspect

    from camval.validate.run import check_model, validate

    func = validate if kind == "validate" else check_model
    return {
        name
        for name, q in inspect.signature(func).parameters.items()
        if q.kind is inspect.Parameter.KEYWORD_ONLY and name != "progress"
    }


def _claimed_yaml(path, fx=2600.0):
    import cv2
    import numpy as np

    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 1280)
    fs.write("image_height", 960)
    fs.write("camera_matrix", np.array([[fx, 0, 639.5], [0, fx, 479.5], [0, 0, 1]]))
    fs.write("distortion_coefficients", np.zeros(5))
    fs.release()
    return str(path)


def test_input_hash_covers_every_option(tmp_path):
    """Each keyword option of validate and check_model, changed alone, changes the hash.

    The options are read from the functions' signatures: an option added there
    without a value here fails, so the hash is checked for it too.
    """
    from dataclasses import replace

    tolerances = tmp_path / "tol.toml"
    tolerances.write_text("[tolerances]\n")
    other = {
        "validate": {
            "target": "checkerboard_9x6_60mm",
            "poses": 7,
            "model": "thick",
            "tolerance_px": 0.2,
            "tolerance_ri": 0.03,
            "camera_model": "rational8",
            "solver": "torch",
            "spp": 8,
            "size": (320, 241),  # the height alone
            "pixel_um": 81.0,
            "f_number": 5.6,
            "focus_mm": 1000.0,
            "tolerances": str(tolerances),
            "seed": 1,
        },
        "check-model": {
            "pixel_um": 6.0,
            "focus_mm": 1000.0,
            "f_number": 5.6,
            "tolerances": str(tolerances),
        },
    }
    claimed = _claimed_yaml(tmp_path / "claimed.yaml")
    for kind, values in other.items():
        assert set(values) == _keyword_options(kind), kind
        (base,) = expand_tasks(
            ["singlet.bk7"],
            kind=kind,
            claimed=[claimed] if kind == "check-model" else None,
            options=TINY if kind == "validate" else {"pixel_um": None, "tolerances": None},
        )
        seen = {base.input_hash}
        for name, value in values.items():
            assert base.options.get(name) != value, name
            h = replace(base, options=base.options | {name: value}).input_hash
            assert h not in seen, (kind, name)
            seen.add(h)
        # the same inputs hash the same: a new Task, the options in another order
        again = replace(base, options=dict(reversed(list(base.options.items()))))
        assert again.input_hash == base.input_hash


def _input_files(tmp_path):
    """A lens, a target, a tolerances and a claimed-model file to edit, in ``tmp_path``."""
    root = Path(__file__).resolve().parents[2]
    lens = tmp_path / "l.toml"
    shutil.copy(root / "lenses" / "singlet.bk7.toml", lens)
    target = tmp_path / "board.toml"
    shutil.copy(root / "synthetic_targets" / "checkerboard_9x6_20mm.toml", target)
    tolerances = tmp_path / "tol.toml"
    tolerances.write_text("[tolerances]\n")
    return lens, target, tolerances, Path(_claimed_yaml(tmp_path / "claimed.yaml"))


def test_input_hash_follows_every_input_file_the_label_and_the_version(tmp_path, monkeypatch):
    """The bytes of the lens, target, tolerances and claimed files, the label, the version."""
    from dataclasses import replace

    import camval

    root = Path(__file__).resolve().parents[2]
    lens, target, tolerances, claimed = _input_files(tmp_path)
    (validate_task,) = expand_tasks(
        [str(lens)], options=TINY | {"target": str(target), "tolerances": str(tolerances)}
    )
    (check_task,) = expand_tasks(
        [str(lens)], kind="check-model", claimed=[str(claimed)], options={"pixel_um": 20.0}
    )
    # which task each file is an input of: the target and tolerances are validate's
    # here, the claimed model check-model's, the lens both
    inputs_of = {
        lens: [True, True],
        target: [True, False],
        tolerances: [True, False],
        claimed: [False, True],
    }
    for path, expect in inputs_of.items():
        before = (validate_task.input_hash, check_task.input_hash)
        text = path.read_text()
        path.write_text(text)  # the same bytes: the same hash
        assert (validate_task.input_hash, check_task.input_hash) == before, path.name
        path.write_text(text + "\n# edited\n")
        changed = [validate_task.input_hash != before[0], check_task.input_hash != before[1]]
        assert changed == expect, path.name
    # a shipped board by name hashes its file; auto hashes the two boards it picks from
    import camval.resources

    shipped = tmp_path / "shipped"
    shutil.copytree(root / "synthetic_targets", shipped)
    real_data_dir = camval.resources.data_dir
    monkeypatch.setattr(
        camval.resources,
        "data_dir",
        lambda name: shipped if name == "synthetic_targets" else real_data_dir(name),
    )
    named = replace(
        validate_task, options=validate_task.options | {"target": "checkerboard_9x6_20mm"}
    )
    auto = replace(validate_task, options=validate_task.options | {"target": "auto"})
    for board, expect in (
        ("checkerboard_9x6_20mm", [True, True]),
        ("checkerboard_9x6_60mm", [False, True]),
    ):
        before = (named.input_hash, auto.input_hash)
        path = shipped / f"{board}.toml"
        path.write_text(path.read_text() + "\n# edited\n")
        assert [named.input_hash != before[0], auto.input_hash != before[1]] == expect, board
    before = validate_task.input_hash
    assert replace(validate_task, label="other").input_hash != before
    monkeypatch.setattr(camval, "__version__", camval.__version__ + ".post1")
    assert validate_task.input_hash != before


def test_resume_runs_again_exactly_the_entry_whose_file_changed(tmp_path, monkeypatch):
    """End to end through run_catalog: edit one input file, resume, that entry alone reruns."""
    lens, target, tolerances, claimed = _input_files(tmp_path)
    tasks = [
        *expand_tasks([str(lens)], options=TINY),
        *expand_tasks(["achromat.100mm"], options=TINY | {"target": str(target)}),
        *expand_tasks(["singlet.bk7"], options=TINY | {"tolerances": str(tolerances)}),
        *expand_tasks(
            ["dgauss.50mm"], kind="check-model", claimed=[str(claimed)], options={"pixel_um": 20.0}
        ),
    ]
    calls: list[str] = []
    monkeypatch.setattr(runner_mod, "run_task", lambda t, h: _fake_entry(t, h, calls))
    out = tmp_path / "run"
    run_catalog(tasks, out, progress=False)
    assert calls == ["l.toml", "achromat.100mm", "singlet.bk7", "dgauss.50mm"]
    calls.clear()
    assert run_catalog(tasks, out, resume=True, progress=False).ran == []
    for path, label in (
        (lens, "l.toml"),
        (target, "achromat.100mm"),
        (tolerances, "singlet.bk7"),
        (claimed, "dgauss.50mm"),
    ):
        path.write_text(path.read_text() + "\n# edited\n")
        run = run_catalog(tasks, out, resume=True, progress=False)
        assert calls == [label], path.name
        assert len(run.kept) == 3 and [e["label"] for e in run.entries] == [t.label for t in tasks]
        calls.clear()


def test_a_cluster_run_gathers_the_same_report_as_serial(tmp_path, monkeypatch):
    """The scheduler path end to end, fast: an in-process two-worker cluster, cheap entries.

    The run on real workers (separate processes, real validations) is the slow lane's
    ``test_local_cluster_equals_serial``; this one holds the submitting, gathering,
    ordering and report writing of the cluster path to the serial run's.
    """
    import distributed

    tasks = expand_tasks(["achromat.100mm", "singlet.bk7"], f_numbers=[2.8, 4, 8], options=TINY)
    log = tmp_path / "ran.txt"  # the stand-in is serialised to the workers: it logs to a file

    def stand_in(task, h):
        import threading

        with open(log, "a") as f:
            f.write(f"{task.label}|{threading.current_thread().name}\n")
        return _fake_entry(task, h, [])

    monkeypatch.setattr(runner_mod, "run_task", stand_in)
    serial = run_catalog(tasks, tmp_path / "serial", progress=False)
    log.unlink()
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        run = run_catalog(
            tasks, tmp_path / "cluster", scheduler=cluster.scheduler_address, progress=False
        )
    ran = [line.split("|") for line in log.read_text().splitlines()]
    assert sorted(label for label, _ in ran) == sorted(t.label for t in tasks)  # each once
    assert all(thread != threading.main_thread().name for _, thread in ran)  # on the workers
    assert [e["label"] for e in run.entries] == [t.label for t in tasks]  # in task order
    assert [e["input_hash"] for e in run.entries] == [t.input_hash for t in tasks]
    assert run.entries == serial.entries
    assert run.exit_code == serial.exit_code == 0
    written = json.loads((tmp_path / "cluster" / "report.json").read_text())
    assert [e["label"] for e in written["lenses"]] == [t.label for t in tasks]

"""The command line: contracts (names, JSON keys), exit codes, no tracebacks."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from camval.cli import main
from camval.optics import load_lens, paraxial_analysis
from tests.conftest import PBRT_TABLES


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_lens_list_json(capsys):
    code, out, _ = run(capsys, "lens", "list", "--json")
    assert code == 0
    names = {e["name"] for e in json.loads(out)}
    assert {
        "dgauss.50mm",
        "telephoto.250mm",
        "wide.22mm",
        "fisheye.10mm",
        "singlet.bk7",
        "achromat.100mm",
    } <= names


INFO_KEYS = {
    "name",
    "efl_mm",
    "bfl_mm",
    "ffl_mm",
    "f_number",
    "working_f_number",
    "entrance_pupil",
    "exit_pupil",
    "principal_planes",
    "total_track_mm",
    "f_eq_mm",
    "magnification",
}


def test_lens_info_json_contract(capsys):
    code, out, _ = run(
        capsys, "lens", "info", "dgauss.50mm", "--focus-mm", "1000", "--f-number", "4", "--json"
    )
    assert code == 0
    doc = json.loads(out)
    assert set(doc) >= INFO_KEYS
    assert set(doc["entrance_pupil"]) >= {"z_mm", "diameter_mm"}
    assert set(doc["exit_pupil"]) >= {"z_mm", "diameter_mm"}
    assert set(doc["principal_planes"]) >= {"front_mm", "rear_mm"}
    d = paraxial_analysis(load_lens("dgauss.50mm"), focus_mm=1000, f_number=4)
    assert doc["efl_mm"] == d.efl_mm and doc["f_eq_mm"] == d.f_eq_mm
    assert doc["f_number"] == pytest.approx(4.0)
    assert doc["magnification"] < 0


def test_lens_info_infinity_is_json_null(capsys):
    code, out, _ = run(capsys, "lens", "info", "singlet.bk7", "--json")
    assert code == 0
    assert json.loads(out)["focus_mm"] is None


def test_lens_info_table_and_path(capsys):
    code, out, _ = run(capsys, "lens", "info", str(PBRT_TABLES / "wide.22mm.dat"))
    assert code == 0
    assert "EFL" in out and "22.0234" in out


def test_convert_and_reload(capsys, tmp_path):
    out_file = tmp_path / "dg.toml"
    code, out, _ = run(
        capsys,
        "lens",
        "convert",
        str(PBRT_TABLES / "dgauss.dat"),
        str(out_file),
        "--dat-convention",
        "separation-before",
        "--abbe-from-catalog",
    )
    assert code == 0 and out_file.exists()
    code, out, _ = run(capsys, "lens", "info", str(out_file), "--json")
    assert json.loads(out)["efl_mm"] == pytest.approx(100.716, abs=1e-3)


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["lens", "info", "nosuchlens"], "not a shipped lens name"),
        (["lens", "info", str(PBRT_TABLES / "dgauss.dat")], "separation BEFORE"),
        (["lens", "info", "dgauss.50mm", "--f-number", "1.2"], "faster than"),
        (["lens", "info", "dgauss.50mm", "--focus-mm", "100"], "closer than the lens can focus"),
        (
            ["lens", "convert", str(PBRT_TABLES / "dgauss.50mm.dat"), "/nonexistent/dir/x.toml"],
            "does not exist",
        ),
    ],
)
def test_user_errors_exit_2_one_line(capsys, argv, match):
    code, _, err = run(capsys, *argv)
    assert code == 2
    assert match in err
    assert err.count("\n") == 1 and "Traceback" not in err


@pytest.mark.parametrize(
    ("argv", "name"),
    [
        (["lens", "convert", str(PBRT_TABLES / "dgauss.50mm.dat")], "x.toml"),
        (["lens", "draw", "dgauss.50mm", "-o"], "x.png"),
        (["lens", "export-camera", "dgauss.50mm", "--format", "opencv", "-o"], "x.yaml"),
    ],
)
def test_output_inside_a_file_says_the_parent_is_a_file(capsys, tmp_path, argv, name):
    blocker = tmp_path / "notes.txt"
    blocker.write_text("a file, not a folder\n")
    out = blocker / name
    code, _, err = run(capsys, *argv, str(out))
    assert code == 2
    assert err == f"camval: error: {out}: {blocker} is a file, not a folder\n"


def test_bad_lens_file_from_subprocess(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        'units = "mm"\n[[surface]]\nradius = 10\nsemi_diameter = 20\nstop = true\n[[surface]]\nradius = inf\nsemi_diameter = 5\n'
    )
    proc = subprocess.run(
        [sys.executable, "-m", "camval", "lens", "info", str(bad)], capture_output=True, text=True
    )
    assert proc.returncode == 2
    assert proc.stderr.startswith(f"camval: error: {bad}:2: surface 1: semi-diameter 20")
    assert "Traceback" not in proc.stderr


def test_python_m_camval_help():
    proc = subprocess.run(
        [sys.executable, "-m", "camval", "--help"], capture_output=True, text=True
    )
    assert proc.returncode == 0 and "lens" in proc.stdout

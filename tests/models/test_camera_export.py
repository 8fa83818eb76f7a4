"""Camera models exported to OpenCV, COLMAP, mrcal and Kalibr files (camval.models.camera_export)."""

from __future__ import annotations

import ast
import json
import os

import numpy as np
import pytest

from camval.cli import main
from camval.models.camera_export import (
    EXPORT_FORMATS,
    CameraExportError,
    export_camera,
    read_camera,
)
from camval.models.camera_fit import fit_camera_models
from camval.sensor.spec import SensorModel
from camval.validate.compare import CameraIntrinsics, project_rays

SENSOR = SensorModel(width_px=640, height_px=480, pixel_pitch_um=20.0)
SIZE = (640, 480)
PP = SENSOR.principal_point_px


def _K(fx: float, fy: float) -> np.ndarray:
    return np.array([[fx, 0.0, PP[0]], [0.0, fy, PP[1]], [0.0, 0.0, 1.0]])


# synthetic models with every term non-zero and awkward digits (exact round trips)
CAMS = {
    "pinhole_k1": CameraIntrinsics(
        "pinhole5", _K(2517.123456789, 2517.123456789), np.array([-0.0705909718, 0, 0, 0, 0]), SIZE
    ),
    "pinhole_k1k2": CameraIntrinsics(
        "pinhole5", _K(2517.1, 2517.1), np.array([-0.07, 0.0123, 0, 0, 0]), SIZE
    ),
    "radtan": CameraIntrinsics(
        "pinhole5", _K(2517.1, 2519.3), np.array([-0.07, 0.0123, 1e-4, -2e-4, 0]), SIZE
    ),
    "pinhole5": CameraIntrinsics(
        "pinhole5", _K(2517.1, 2517.1), np.array([-0.07, 0.0123, 1e-4, -2e-4, 0.31]), SIZE
    ),
    "rational8": CameraIntrinsics(
        "rational8",
        _K(2517.1, 2517.1),
        np.array([-0.07, 0.0123, 1e-4, -2e-4, 0.31, 0.01, -0.02, 0.003]),
        SIZE,
    ),
    "thinprism12": CameraIntrinsics(
        "thinprism12",
        _K(2517.1, 2517.1),
        np.array([-0.07, 0.0123, 1e-4, -2e-4, 0.31, 0.01, -0.02, 0.003, 1e-5, -2e-5, 3e-5, 4e-6]),
        SIZE,
    ),
    "fisheye": CameraIntrinsics(
        "fisheye", _K(2517.1, 2517.1), np.array([-0.01, 0.002, -3e-4, 4e-5]), SIZE
    ),
    "omnidir": CameraIntrinsics(
        "omnidir", _K(5034.2, 5034.2), np.array([-0.01, 0.002, 1e-4, -2e-4]), SIZE, 0.987654321
    ),
}
# which synthetic model each format holds, and under which of its own names
HOLDS = {
    "opencv": {k: c.camera_model for k, c in CAMS.items()},
    "colmap": {
        "pinhole_k1": "SIMPLE_RADIAL",
        "pinhole_k1k2": "RADIAL",
        "radtan": "OPENCV",
        "pinhole5": "FULL_OPENCV",
        "rational8": "FULL_OPENCV",
        "fisheye": "OPENCV_FISHEYE",
    },
    "mrcal": {
        "pinhole_k1": "LENSMODEL_OPENCV4",
        "radtan": "LENSMODEL_OPENCV4",
        "pinhole5": "LENSMODEL_OPENCV5",
        "rational8": "LENSMODEL_OPENCV8",
        "thinprism12": "LENSMODEL_OPENCV12",
    },
    "kalibr": {
        "pinhole_k1": "pinhole-radtan",
        "radtan": "pinhole-radtan",
        "fisheye": "pinhole-equi",
        "omnidir": "omni-radtan",
    },
}
NAME = {
    "opencv": "cam.yaml",
    "colmap": "cameras.txt",
    "mrcal": "cam.cameramodel",
    "kalibr": "camchain.yaml",
}


def _rays(max_field_deg: float = 8.0, n: int = 15) -> np.ndarray:
    th = np.radians(np.linspace(0.0, max_field_deg, n))
    ph = np.linspace(0.0, 2 * np.pi, 7, endpoint=False)
    t, p = np.meshgrid(th, ph)
    t, p = t.ravel(), p.ravel()
    return np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=-1)


def _padded(d: np.ndarray, n: int = 12) -> np.ndarray:
    out = np.zeros(n)
    out[: len(d)] = d
    return out


def _close(a, b, rel=1e-12):
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape
    assert np.all(np.abs(a - b) <= rel * np.maximum(np.abs(b), 1e-300) + 1e-300), (a, b)


@pytest.fixture(scope="module")
def table():
    return fit_camera_models("dgauss.50mm", SENSOR)


@pytest.mark.parametrize(("fmt", "key"), [(f, k) for f in HOLDS for k in HOLDS[f]])
def test_round_trip_through_camval_reader(tmp_path, fmt, key):
    cam = CAMS[key]
    path = tmp_path / NAME[fmt]
    written = export_camera(cam, SIZE, fmt, path, pixel_pitch_mm=0.02)
    assert written.native_model == HOLDS[fmt][key]
    back = read_camera(path, fmt)
    assert back.native_model == HOLDS[fmt][key]
    assert read_camera(path).fmt == fmt  # guessed from the name
    _close(back.camera.K, cam.K)
    d_back = back.camera.dist
    if cam.camera_model in ("fisheye", "omnidir"):
        assert back.camera.camera_model == cam.camera_model
        _close(d_back, cam.dist)
    else:
        _close(_padded(d_back), _padded(cam.dist))
    if cam.xi is not None:
        assert back.camera.xi == pytest.approx(cam.xi, rel=1e-12)
    assert back.camera.image_size == SIZE
    # same projection (the family may be named differently, e.g. OPENCV4 -> pinhole5)
    rays = _rays()
    _close(project_rays(back.camera, rays), project_rays(cam, rays), rel=1e-10)
    assert sorted(os.listdir(tmp_path)) == [path.name]  # no temporary left behind


def test_colmap_principal_point_is_half_a_pixel_on(tmp_path):
    for key in ("pinhole_k1", "radtan", "rational8", "fisheye"):
        cam = CAMS[key]
        path = tmp_path / f"{key}.txt"
        export_camera(cam, SIZE, "colmap", path)
        row = next(s for s in path.read_text().splitlines() if not s.startswith("#")).split()
        model, w, h, params = row[1], int(row[2]), int(row[3]), [float(v) for v in row[4:]]
        assert (w, h) == SIZE
        cx, cy = (params[1], params[2]) if model == "SIMPLE_RADIAL" else (params[2], params[3])
        # OpenCV's (W-1)/2 becomes COLMAP's W/2: exactly +0.5 px
        assert (cx, cy) == (cam.K[0, 2] + 0.5, cam.K[1, 2] + 0.5) == (SIZE[0] / 2, SIZE[1] / 2)
        back = read_camera(path)
        assert (back.camera.K[0, 2], back.camera.K[1, 2]) == (cam.K[0, 2], cam.K[1, 2])


def test_opencv_yaml_read_by_cv2_projects_like_camval(tmp_path):
    cv2 = pytest.importorskip("cv2")
    rays = _rays()
    for key in ("pinhole5", "rational8", "thinprism12", "fisheye", "omnidir"):
        cam = CAMS[key]
        path = tmp_path / f"{key}.yaml"
        export_camera(cam, SIZE, "opencv", path, pixel_pitch_mm=0.02)
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
        K = fs.getNode("camera_matrix").mat()
        d = fs.getNode("distortion_coefficients").mat()
        assert fs.getNode("camera_model").string() == cam.camera_model
        assert fs.getNode("image_width").real() == SIZE[0]
        assert fs.getNode("pixel_pitch_mm").real() == 0.02
        xi = None if fs.getNode("xi").empty() else fs.getNode("xi").real()
        fs.release()
        r0 = np.zeros(3)
        if key == "fisheye":
            uv, _ = cv2.fisheye.projectPoints(rays.reshape(-1, 1, 3), r0, r0, K, d)
        elif key == "omnidir":
            uv, _ = cv2.omnidir.projectPoints(
                rays.reshape(1, -1, 3), r0.reshape(1, 3), r0.reshape(1, 3), K, xi, d
            )
        else:
            uv, _ = cv2.projectPoints(rays, r0, r0, K, d)
        _close(uv.reshape(-1, 2), project_rays(cam, rays), rel=1e-12)


def test_fitted_models_export(tmp_path, table):
    for name in ("pinhole_k1", "pinhole5", "rational8", "fisheye", "omnidir"):
        m = table.model(name)
        path = tmp_path / f"{name}.yaml"
        export_camera(m, SIZE, "opencv", path, pixel_pitch_mm=0.02)
        back = read_camera(path)
        assert back.camera.camera_model == m.camera_model
        _close(back.camera.K, m.K)
        _close(back.camera.dist, m.dist)
        assert back.pixel_pitch_mm == 0.02


def test_opencv_yaml_passes_check_model(tmp_path, table):
    from camval.validate.run import check_model

    assert table.recommended is not None
    path = tmp_path / "claimed.yaml"
    export_camera(table.model(table.recommended), SIZE, "opencv", path, pixel_pitch_mm=0.02)
    result = check_model("dgauss.50mm", path)
    failed = [c for c in result.comparisons if not c.passed]
    assert result.passed, failed
    assert result.settings["pixel_pitch_mm"] == 0.02


def test_pycolmap_projects_like_opencv_plus_half_pixel(tmp_path):
    pycolmap = pytest.importorskip("pycolmap")
    rays = _rays()
    for key in ("pinhole_k1", "pinhole_k1k2", "radtan", "pinhole5", "rational8", "fisheye"):
        cam = CAMS[key]
        folder = tmp_path / key
        folder.mkdir()
        export_camera(cam, SIZE, "colmap", folder / "cameras.txt")
        (folder / "images.txt").write_text("")
        (folder / "points3D.txt").write_text("")
        rec = pycolmap.Reconstruction(str(folder))  # COLMAP's own text reader
        pc = rec.cameras[1]
        assert pc.model.name == HOLDS["colmap"][key]
        assert (pc.width, pc.height) == SIZE
        uv = np.asarray(pc.img_from_cam(rays), float)
        np.testing.assert_allclose(uv, project_rays(cam, rays) + 0.5, rtol=0, atol=1e-9)


def test_mrcal_file_matches_documented_format(tmp_path):
    cam = CAMS["rational8"]
    path = tmp_path / "cam.cameramodel"
    export_camera(cam, SIZE, "mrcal", path)
    doc = ast.literal_eval(path.read_text())  # a Python-literal dict, comments allowed
    assert set(doc) == {"lensmodel", "intrinsics", "extrinsics", "imagersize"}
    assert doc["lensmodel"] == "LENSMODEL_OPENCV8"
    fx, fy, cx, cy, *dist = doc["intrinsics"]
    assert (fx, fy, cx, cy) == (cam.K[0, 0], cam.K[1, 1], PP[0], PP[1])  # OpenCV's pixel centres
    assert dist == list(cam.dist)
    assert doc["extrinsics"] == [0.0] * 6
    assert doc["imagersize"] == list(SIZE)


def test_kalibr_file_matches_documented_format(tmp_path):
    yaml = pytest.importorskip("yaml")  # an independent YAML 1.1 reader (Kalibr uses PyYAML)
    path = tmp_path / "camchain.yaml"
    export_camera(CAMS["omnidir"], SIZE, "kalibr", path)
    c = yaml.safe_load(path.read_text())["cam0"]
    assert c["camera_model"] == "omni" and c["distortion_model"] == "radtan"
    cam = CAMS["omnidir"]
    assert c["intrinsics"] == [cam.xi, cam.K[0, 0], cam.K[1, 1], PP[0], PP[1]]
    assert c["distortion_coeffs"] == list(cam.dist)
    assert c["resolution"] == list(SIZE)
    export_camera(CAMS["fisheye"], SIZE, "kalibr", path)
    c = yaml.safe_load(path.read_text())["cam0"]
    assert (c["camera_model"], c["distortion_model"]) == ("pinhole", "equidistant")
    assert c["intrinsics"] == [CAMS["fisheye"].K[0, 0], CAMS["fisheye"].K[1, 1], PP[0], PP[1]]
    assert c["distortion_coeffs"] == list(CAMS["fisheye"].dist)
    export_camera(CAMS["radtan"], SIZE, "kalibr", path)
    c = yaml.safe_load(path.read_text())["cam0"]
    assert (c["camera_model"], c["distortion_model"]) == ("pinhole", "radtan")
    assert c["distortion_coeffs"] == list(CAMS["radtan"].dist[:4])


@pytest.mark.parametrize(
    ("fmt", "key", "words"),
    [
        ("colmap", "omnidir", "OPENCV_FISHEYE"),
        ("colmap", "thinprism12", "thin-prism"),
        ("mrcal", "fisheye", "LENSMODEL_OPENCV12"),
        ("mrcal", "omnidir", "LENSMODEL_OPENCV4"),
        ("kalibr", "pinhole5", "k3 = 0.31"),
        ("kalibr", "rational8", "pinhole-radtan"),
    ],
)
def test_model_a_format_cannot_hold(tmp_path, fmt, key, words):
    path = tmp_path / "out"
    with pytest.raises(CameraExportError, match=words) as exc:
        export_camera(CAMS[key], SIZE, fmt, path)
    assert ", ".join(EXPORT_FORMATS[fmt]) in str(exc.value)
    assert os.listdir(tmp_path) == []


def test_bad_format_and_unwritable_path(tmp_path):
    with pytest.raises(CameraExportError, match="unknown camera format"):
        export_camera(CAMS["pinhole5"], SIZE, "matlab", tmp_path / "x")
    with pytest.raises(CameraExportError, match="does not exist"):
        export_camera(CAMS["pinhole5"], SIZE, "opencv", tmp_path / "no" / "x.yaml")
    with pytest.raises(CameraExportError, match="is a folder"):
        export_camera(CAMS["pinhole5"], SIZE, "opencv", tmp_path)
    # ways to fail that hold for every user, root included: a "folder" that is a file,
    # and a name of 255 bytes (the most a folder entry holds) whose temporary file's
    # name is longer, so that the write itself fails (ENAMETOOLONG)
    afile = tmp_path / "afile"
    afile.write_text("keep")
    with pytest.raises(CameraExportError, match="is a file, not a folder"):
        export_camera(CAMS["pinhole5"], SIZE, "colmap", afile / "cameras.txt")
    for fmt, suffix in (("mrcal", ".cameramodel"), ("opencv", ".yaml")):
        name = "x" * (255 - len(suffix)) + suffix
        with pytest.raises(CameraExportError, match="cannot write") as exc:
            export_camera(CAMS["pinhole5"], SIZE, fmt, tmp_path / name)
        assert "too long" in str(exc.value) and "\n" not in str(exc.value)
    # nothing left behind, the file in the way untouched
    assert os.listdir(tmp_path) == ["afile"] and afile.read_text() == "keep"


def test_write_is_atomic_over_an_existing_file(tmp_path):
    path = tmp_path / "cam.cameramodel"
    path.write_text("old")
    with pytest.raises(CameraExportError):
        export_camera(CAMS["fisheye"], SIZE, "mrcal", path)
    assert path.read_text() == "old"  # a refused export leaves the old file alone
    export_camera(CAMS["pinhole5"], SIZE, "mrcal", path)
    assert read_camera(path).native_model == "LENSMODEL_OPENCV5"
    assert os.listdir(tmp_path) == ["cam.cameramodel"]


# --- the command line ----------------------------------------------------------------


def _cli(argv, capsys):
    rc = main(["lens", "export-camera", "dgauss.50mm", "--size", "640x480", *argv])
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.mark.parametrize(
    "argv",
    [
        ["--format", "matlab"],
        ["--format", "opencv", "--model", "nosuch"],
        ["--format", "colmap", "--model", "omnidir"],
        ["--format", "kalibr", "--model", "pinhole5"],
        ["--format", "mrcal", "--model", "fisheye"],
    ],
)
def test_cli_bad_input_exits_2_with_one_line_and_no_file(tmp_path, capsys, argv):
    out_file = tmp_path / "out.file"
    rc, out, err = _cli([*argv, "-o", str(out_file)], capsys)
    assert rc == 2
    assert out == ""
    assert len(err.strip().splitlines()) == 1 and err.startswith("camval: error: ")
    assert os.listdir(tmp_path) == []


def test_cli_unwritable_path_exits_2(tmp_path, capsys):
    rc, _, err = _cli(["--format", "opencv", "-o", str(tmp_path / "no" / "c.yaml")], capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "does not exist" in err


def test_cli_writes_a_format_that_reads_back(tmp_path, capsys):
    # one CLI fit and write (the slow lane writes every format through the CLI)
    path = tmp_path / NAME["mrcal"]
    rc, out, err = _cli(["--format", "mrcal", "-o", str(path)], capsys)
    assert rc == 0 and out.startswith(f"Wrote {path}") and "pinhole_k1" in out, err
    back = read_camera(path, "mrcal")
    assert back.camera.image_size == SIZE


@pytest.mark.slow
def test_cli_writes_each_format(tmp_path, capsys):
    for fmt in ("opencv", "colmap", "mrcal", "kalibr"):
        path = tmp_path / NAME[fmt]
        rc, out, err = _cli(["--format", fmt, "-o", str(path)], capsys)
        assert rc == 0, err
        assert out.startswith(f"Wrote {path}") and "pinhole_k1" in out
        back = read_camera(path, fmt)
        assert back.camera.image_size == SIZE
    rc, out, _ = _cli(
        ["--format", "colmap", "--model", "fisheye", "--json", "-o", str(tmp_path / "f.txt")],
        capsys,
    )
    doc = json.loads(out)
    assert rc == 0 and doc["native_model"] == "OPENCV_FISHEYE" and doc["model"] == "fisheye"


def test_cli_unwritable_output_exits_2(tmp_path, capsys):
    # a name of 255 bytes: its temporary file cannot be made, by any user
    out_path = tmp_path / ("x" * 243 + ".cameramodel")
    rc, out, err = _cli(["--format", "mrcal", "-o", str(out_path)], capsys)
    assert rc == 2 and out == "" and len(err.strip().splitlines()) == 1 and "cannot write" in err
    assert os.listdir(tmp_path) == []


def test_reader_refuses_unknown_native_models(tmp_path):
    path = tmp_path / "cameras.txt"
    path.write_text("1 FOV 640 480 500 500 320 240 0.1\n")
    with pytest.raises(CameraExportError, match="does not read the colmap model 'FOV'"):
        read_camera(path)
    with pytest.raises(CameraExportError, match="no such file"):
        read_camera(tmp_path / "missing.yaml")


def test_omnidir_yaml_passes_check_model(tmp_path, table):
    from camval.validate.run import check_model

    path = tmp_path / "omni.yaml"
    export_camera(table.model("omnidir"), SIZE, "opencv", path, pixel_pitch_mm=0.02)
    assert check_model("dgauss.50mm", path).passed


def test_kalibr_reader_without_pyyaml(tmp_path, monkeypatch):
    import sys

    path = tmp_path / "camchain.yaml"
    export_camera(CAMS["omnidir"], SIZE, "kalibr", path)
    with_yaml = read_camera(path)
    monkeypatch.setitem(sys.modules, "yaml", None)  # import yaml now fails
    back = read_camera(path)
    assert back.native_model == "omni-radtan"
    _close(back.camera.K, with_yaml.camera.K)
    _close(back.camera.dist, CAMS["omnidir"].dist)
    assert back.camera.xi == CAMS["omnidir"].xi


@pytest.mark.parametrize(
    ("fmt", "name"),
    [("colmap", "cameras.txt"), ("mrcal", "cam.cameramodel"), ("kalibr", "camchain.yaml")],
)
def test_check_model_reads_every_export_format(tmp_path, table, fmt, name):
    """check-model --claimed takes the other tools' files too (their pixel pitch from --pixel-um)."""
    from camval.validate.run import check_model

    path = tmp_path / name
    export_camera(table.model("pinhole_k1k2"), SIZE, fmt, path)
    r = check_model("dgauss.50mm", path, pixel_um=SENSOR.pixel_pitch_mm * 1000)
    assert r.passed, [(c.name, c.value) for c in r.comparisons if not c.passed]
    # the principal point comes back in OpenCV's convention (COLMAP's +0.5 px undone)
    by = {c.name: c for c in r.comparisons}
    assert by["principal_point"].value < 1e-9

"""Write calibrations as OpenCV FileStorage YAML and JSON (atomically)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from camval.calibrate.opencv import CalibrationResult
from camval.fileio import temporary_name, write_json

__all__ = ["write_calibration"]


def write_calibration(
    result: CalibrationResult,
    out_dir: Path,
    *,
    pixel_pitch_mm: float | None = None,
    extra: dict | None = None,
) -> tuple[Path, Path]:
    """Write ``calibration.yaml`` and ``calibration.json`` into ``out_dir``.

    The YAML is OpenCV FileStorage with ``camera_matrix``, ``distortion_coefficients``,
    ``image_width`` and ``image_height``; ``extra`` keys (e.g. ``cross_validation``)
    are added to the JSON.
    """
    import cv2

    out_dir.mkdir(parents=True, exist_ok=True)
    yaml_path, json_path = out_dir / "calibration.yaml", out_dir / "calibration.json"
    tmp = str(temporary_name(yaml_path, ".yaml"))  # OpenCV creates it, with the umask
    try:
        fs = cv2.FileStorage(tmp, cv2.FILE_STORAGE_WRITE)
        fs.write("image_width", int(result.image_size[0]))
        fs.write("image_height", int(result.image_size[1]))
        fs.write("camera_model", result.camera_model)
        fs.write("camera_matrix", np.asarray(result.K, dtype=np.float64))
        fs.write(
            "distortion_coefficients", np.asarray(result.dist, dtype=np.float64).reshape(1, -1)
        )
        if result.xi is not None:
            fs.write("xi", float(result.xi))
        fs.write("rms_px", float(result.rms_px))
        if pixel_pitch_mm is not None:
            fs.write("pixel_pitch_mm", float(pixel_pitch_mm))
        fs.release()
        os.replace(tmp, yaml_path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    doc = result.as_dict()
    if pixel_pitch_mm is not None:
        doc["pixel_pitch_mm"] = pixel_pitch_mm
    doc.update(extra or {})
    write_json(json_path, doc)
    return yaml_path, json_path

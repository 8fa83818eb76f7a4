"""--model auto: the cheapest rung whose predicted error meets the tolerance, checked by rendering."""

from __future__ import annotations

import math

import numpy as np
import pytest

from camval.cli import main
from camval.detect.checkerboard import detect_checkerboard
from camval.errors import CamvalError
from camval.models import make_model
from camval.optics import load_lens, paraxial_analysis
from camval.scene.auto import CornerPilot, choose_model
from camval.scene.views import board_poses, default_distance_mm, focus_for_distance, render_views
from camval.sensor.spec import SensorModel
from camval.targets.definitions import load_target
from camval.trace.system import from_paraxial
from tests.conftest import tiny_render_args

SENSOR = SensorModel(width_px=640, height_px=480, pixel_pitch_um=40.0)
BOARD = load_target("checkerboard_9x6_20mm")


def scene(name, count=4):
    p = load_lens(name)
    distance = default_distance_mm(BOARD, paraxial_analysis(p, f_number=8.0).f_eq_mm, SENSOR)
    par = paraxial_analysis(p, f_number=8.0, focus_mm=focus_for_distance(p, distance, f_number=8.0))
    poses = board_poses(
        from_paraxial(p, par), BOARD, SENSOR, count=count, distance_mm=distance, seed=3
    )
    pts = np.concatenate([q.to_cam(BOARD.corners_mm) for q in poses])
    return p, par, poses, pts


def corners(p, par, poses, model, spp, seed=1):
    rs = render_views(
        p,
        BOARD,
        sensor=SENSOR,
        model=model,
        poses=poses,
        spp=spp,
        f_number=8.0,
        focus_mm=par.focus_mm,
        seed=seed,
        noise=False,
    )
    out = []
    for v in rs.views:
        d = detect_checkerboard(v.dn, BOARD.inner_corners, method="subpix")
        assert d.found
        out.append(d.corners_px)
    return np.concatenate(out)


@pytest.mark.parametrize(
    ("name", "tolerance_px", "expected"),
    [
        pytest.param("wide.22mm", 1.5, "mapped", marks=pytest.mark.slow),
        pytest.param("telephoto.250mm", 1.0, "pinhole_dof", marks=pytest.mark.slow),
    ],
)
def test_the_choice_meets_its_tolerance_against_the_traced_reference(name, tolerance_px, expected):
    p, par, poses, pts = scene(name, count=2)
    choice = choose_model(
        from_paraxial(p, par),
        SENSOR,
        pts,
        tolerance_px=tolerance_px,
        target=BOARD,
        poses=poses,
        spp=16,
    )
    assert (choice.model, choice.spp) == (expected, 16), choice.reason
    chosen = choice.predictions[[q.model for q in choice.predictions].index(expected)]
    assert chosen.meets(tolerance_px, 0.02) and chosen.noise_px > 0
    # every cheaper rung is predicted to miss
    for q in choice.predictions[: [q.model for q in choice.predictions].index(expected)]:
        assert not q.meets(tolerance_px, 0.02)
    # rendered: the chosen rung's corners against the spectral trace at 128 samples
    reference = corners(p, par, poses, "spectral", 128)
    measured = np.hypot(*(corners(p, par, poses, expected, 16) - reference).T)
    assert measured.max() <= tolerance_px
    # and the pinhole, predicted to miss on position for the wide lens, does miss
    if name == "wide.22mm":
        pinhole = np.hypot(*(corners(p, par, poses, "pinhole", 16) - reference).T)
        assert pinhole.max() > tolerance_px


@pytest.mark.slow
def test_auto_raises_the_samples_where_the_sampling_noise_needs_them():
    # the double-Gauss at 1 px: only the traces are close enough, and at 4 samples
    # their corners scatter by more than the tolerance
    p, par, poses, pts = scene("dgauss.50mm", count=2)
    choice = choose_model(
        from_paraxial(p, par), SENSOR, pts, tolerance_px=1.0, target=BOARD, poses=poses, spp=4
    )
    assert choice.model in ("geometric", "spectral") and choice.spp > 4, choice.reason
    assert f"{choice.spp} spp, not 4" in choice.reason
    reference = corners(p, par, poses, "spectral", 128)
    # one render's worst corner is a noisy statistic (seeds 1-4: 1.52, 0.99, 1.42,
    # 1.70 px): hold the mean over four seeds to the tolerance (1.41 px; seeds 5-8:
    # 1.69), and show the scatter alone, without the reference, exceeds it (1.42 px)
    runs = np.stack([corners(p, par, poses, choice.model, 4, seed=s) for s in range(1, 5)])
    worst = np.hypot(*np.moveaxis(runs - reference, -1, 0)).max(axis=1)
    assert worst.mean() > 1.0
    # each render's worst distance from the seeds' mean, the mean's own noise put back
    # (deviations from a mean of n scatter √((n-1)/n) times less)
    scatter = np.hypot(*np.moveaxis(runs - runs.mean(axis=0), -1, 0)).max(axis=1)
    assert scatter.mean() * np.sqrt(len(runs) / (len(runs) - 1)) > 1.0
    # at the samples chosen the corners meet it (0.54 px; seeds 2-4: 0.57, 0.51, 0.52)
    chosen = np.hypot(*(corners(p, par, poses, choice.model, choice.spp) - reference).T)
    assert chosen.max() <= 1.0


@pytest.mark.slow
def test_piloted_noise_matches_the_scatter_of_whole_renders():
    # the pilot's σ (largest per-corner RMS scatter over its windows) against the
    # scatter of the detected corners of whole renders with different seeds
    p, par, poses, pts = scene("dgauss.50mm", count=2)
    rad = SENSOR.half_diagonal_mm * 1.001
    build = {"focus_mm": par.focus_mm, "f_number": 8.0, "max_film_radius_mm": rad}
    geometric = make_model("geometric", p, **build)
    pilot = CornerPilot(
        par, BOARD, poses, SENSOR, geometric, mapped=make_model("mapped", p, **build), seed=2
    )
    bias, beyond_noise, noise = pilot.measure(geometric, 16)
    sigma_pilot = noise / np.sqrt(np.log(len(pts)))
    runs = np.stack([corners(p, par, poses, "geometric", 16, seed=s) for s in range(5)])
    scatter = runs - runs.mean(axis=0)
    sigma_whole = np.sqrt((scatter**2).sum(axis=(0, 2)) / (len(runs) - 1)).max()
    assert 0.5 * sigma_whole <= sigma_pilot <= 2.0 * sigma_whole
    # held to itself, a rung's detected bias is its noise (of the mean of six renders
    # and of the one reference render), not a model error
    assert bias <= 1.5 * noise and beyond_noise <= 0.5 * sigma_pilot
    # more samples, less noise
    assert pilot.measure(geometric, 64)[2] < 0.7 * noise


class _GaussianPilot(CornerPilot):
    """A pilot whose renders are replaced by Gaussian corner scatter of known σ.

    The refined corners of each render are the placed ones plus N(0, σ²) in x and y:
    ``SIGMA_PX`` at the first pilot corner (the one every maximum then picks) and a
    thousandth of it elsewhere; the reference's scatter falls as ``spp^-1/2``.
    """

    SIGMA_PX = 0.2

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.sigma = np.full(len(self.chosen), 1e-3 * self.SIGMA_PX)
        self.sigma[0] = self.SIGMA_PX
        self.rng = np.random.default_rng(7)

    def _detect(self, model, spp, repeats, stream=0):
        s = self.sigma * math.sqrt(16 / spp)
        noise = self.rng.normal(0.0, 1.0, (len(self.chosen), repeats, 2)) * s[:, None, None]
        return self.corners_px[:, None, :] + noise


def test_pilot_noise_is_an_unbiased_scatter_of_its_repeats():
    # render-free: the pilot's arithmetic against corner scatter of known σ. Its noise
    # is the largest per-corner RMS scatter sqrt(Σ (x - x̄)² / (R - 1)) over R = 6
    # repeats, times sqrt(ln N); at the σ corner its square over 2 σ² is chi² with
    # 2 (R - 1) = 10 degrees of freedom over 10, so 2000 measurements average to 1
    # within sqrt(1 / 10 / 2000) = 0.007 (measured 0.9980), while dividing by R would
    # give 5/6 = 0.833. The detected bias (the mean's distance from the reference) at
    # that corner has mean square 2 σ² (1 / R + spp / ref_spp), within 0.022 (an
    # exponential's mean over 2000): measured 0.9973
    p, par, poses, _ = scene("dgauss.50mm", count=2)
    pinhole = make_model("pinhole", p, focus_mm=par.focus_mm, f_number=8.0)
    pilot = _GaussianPilot(par, BOARD, poses, SENSOR, pinhole, mapped=pinhole, seed=2)
    assert (pilot.repeats, pilot.total_corners) == (6, 108)
    spp, ref_spp = 16, CornerPilot.REFERENCE_SPP
    runs = []
    for _ in range(2000):
        pilot._references.clear()  # a fresh reference render each time
        runs.append(pilot.measure(pinhole, spp))
    bias, _, noise = np.array(runs).T
    sigma2 = 2 * pilot.SIGMA_PX**2
    noise_ratio = float(np.mean((noise / math.sqrt(math.log(108))) ** 2) / sigma2)
    assert 0.97 < noise_ratio < 1.03, noise_ratio
    bias_ratio = float(np.mean(bias**2) / (sigma2 * (1 / 6 + spp / ref_spp)))
    assert 0.92 < bias_ratio < 1.08, bias_ratio


@pytest.mark.slow
def test_looser_tolerance_never_picks_a_dearer_rung():
    p, par, _, pts = scene("dgauss.50mm", count=3)
    order = ["pinhole", "pinhole_dof", "thin", "thick", "mapped", "geometric", "spectral"]
    ranks = [
        order.index(choose_model(from_paraxial(p, par), SENSOR, pts, tolerance_px=t).model)
        for t in (0.05, 0.5, 2.0, 20.0)
    ]
    assert ranks == sorted(ranks, reverse=True)
    assert ranks[-1] == 0  # 20 px: the pinhole is enough


def test_auto_needs_a_tolerance(tmp_path, capsys):
    args = tiny_render_args(tmp_path / "r")
    assert main([*args, "--model", "auto"]) == 2
    assert "--tolerance-px" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


@pytest.mark.slow
def test_auto_refuses_a_tolerance_no_rung_meets_and_chooses_where_one_does(tmp_path, capsys):
    args = tiny_render_args(tmp_path / "r")
    # squares of 4 px: no render's corners can be trusted to 5 px
    assert main([*args, "--model", "auto", "--tolerance-px", "5"]) == 2
    assert "no rung meets 5 px" in capsys.readouterr().err
    larger = ["--size", "320x240", "--pixel-um", "80"]
    assert main([*args, *larger, "--model", "auto", "--tolerance-px", "5"]) == 0
    assert "model auto chose" in capsys.readouterr().out


def test_the_truth_held_to_decides_which_trace_carries_the_colour():
    # polychromatic truth: the monochrome trace errs by the lateral colour; held to
    # the monochrome trace (validate's truth), the spectral one does, by the same
    p, par, _, pts = scene("dgauss.50mm", count=2)
    colour = {}
    for truth in ("spectral", "geometric"):
        c = choose_model(from_paraxial(p, par), SENSOR, pts, tolerance_px=1.0, truth=truth)
        colour[truth] = {q.model: q.position_px for q in c.predictions}
    # (by definition: the truth's own trace errs by nothing)
    assert colour["spectral"]["spectral"] == 0.0 == colour["geometric"]["geometric"]
    # independent: real chief rays of the scene points' fields (as the paraxial entrance
    # pupil sees them, the object on the focused plane) traced at the spectral nodes
    # to the reference image plane; their V(λ)-weighted mean height (the CIE 1924
    # table at the nodes, not camval's fit) less the reference wavelength's, the
    # largest over the points, px
    from camval.models.spectral import DEFAULT_WAVELENGTHS_NM
    from camval.render.frames import lens_from_cam
    from camval.trace.chief import trace_chief_rays
    from camval.trace.tracer import lens_geometry

    lens = lens_from_cam(pts, par.entrance_pupil_z_mm)
    theta = np.arctan2(np.hypot(lens[:, 0], lens[:, 1]), par.entrance_pupil_z_mm - lens[:, 2])
    g = lens_geometry(p, par)

    def chief_height(lam):
        return trace_chief_rays(g, par, theta, wavelength_nm=lam).image_height_mm

    assert DEFAULT_WAVELENGTHS_NM == (470.0, 515.0, 560.0, 605.0, 650.0)
    v = np.array([0.09098, 0.60820, 0.99500, 0.56680, 0.10700])  # CIE V(λ) at the nodes
    nodes = zip(v / v.sum(), DEFAULT_WAVELENGTHS_NM, strict=True)
    lateral = sum(w * chief_height(lam) for w, lam in nodes) - chief_height(par.wavelength_nm)
    assert np.isfinite(lateral).all()
    expected = np.max(np.abs(lateral)) / SENSOR.pixel_pitch_mm
    assert expected > 0.3  # 0.341 px
    # auto: 0.346 px from PSF centroids with camval's V(λ) fit (0.350 px from these
    # chief rays with it); reversed weights would give 0.324
    assert colour["spectral"]["geometric"] == pytest.approx(expected, rel=0.03)
    assert colour["geometric"]["spectral"] == pytest.approx(expected, rel=0.03)
    # changing the truth moves every rung's targets by the lateral colour, no more
    for rung in ("pinhole", "thin", "thick", "mapped"):
        moved = abs(colour["spectral"][rung] - colour["geometric"][rung])
        assert moved <= colour["spectral"]["geometric"] + 1e-9
    with pytest.raises(CamvalError, match="truth"):
        choose_model(from_paraxial(p, par), SENSOR, pts, tolerance_px=1.0, truth="mono")

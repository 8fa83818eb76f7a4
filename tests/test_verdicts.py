"""pass needs a resolved value within tolerance; fail needs it out by more than 3 sigma."""

from __future__ import annotations

import math

import pytest

from camval.validate.comparisons import Comparison, LensValidation, judged
from camval.verdicts import EXIT_CODES, judge, overall_verdict, verdict_of


@pytest.mark.parametrize(
    ("value", "tolerance", "sigma", "expected"),
    [
        (0.9, 1.0, 0.3, "pass"),  # within, sigma at most a third
        (0.9, 1.0, 1 / 3, "pass"),
        (0.9, 1.0, 0.34, "inconclusive"),  # within, but sigma too large to tell
        (0.1, 1.0, 2.8, "inconclusive"),  # the default double-Gauss principal point
        (1.0, 1.0, None, "pass"),  # known exactly (a claimed model)
        (1.01, 1.0, None, "fail"),
        (1.5, 1.0, 0.2, "inconclusive"),  # over by 2.5 sigma
        (1.61, 1.0, 0.2, "fail"),  # over by more than 3 sigma
        (math.inf, 1.0, 0.2, "fail"),
        (math.nan, 1.0, 0.2, "fail"),
    ],
)
def test_judge(value, tolerance, sigma, expected):
    verdict, why = judge(value, tolerance, sigma, "px")
    assert verdict == expected
    assert bool(why) == (expected == "inconclusive")


def test_inconclusive_says_which_way():
    assert "could not have told otherwise" in judge(0.5, 1.0, 0.5, "px")[1]
    assert "within 3σ" in judge(1.2, 1.0, 0.5, "px")[1]


def test_a_comparison_keeps_its_tolerance_and_passed_follows_the_verdict():
    c = judged("principal_point", 0.4, 1.2, 2.8, "px", "(640.4, 480.0)")
    assert (c.tolerance, c.verdict, c.passed) == (1.2, "inconclusive", False)
    assert c.detail.startswith("(640.4, 480.0); inconclusive")
    d = c.as_dict()
    assert (d["verdict"], d["sigma"], d["tolerance"], d["passed"]) == (
        "inconclusive",
        2.8,
        1.2,
        False,
    )
    # a comparison made with passed alone keeps its meaning
    assert Comparison("x", 1.0, 2.0, "px", True).verdict == "pass"
    assert Comparison("x", 3.0, 2.0, "px", False).verdict == "fail"
    with pytest.raises(ValueError, match="verdict"):
        Comparison("x", 1.0, 2.0, "px", True, verdict="maybe")


def test_a_lens_and_a_run_take_the_most_serious_verdict():
    ok = judged("a", 0.1, 1.0, 0.1, "px")
    unsure = judged("b", 0.1, 1.0, 0.9, "px")
    bad = judged("c", 5.0, 1.0, 0.1, "px")
    assert (
        LensValidation("l", False, [ok, unsure], {}, {}).exit_code
        == EXIT_CODES["inconclusive"]
        == 3
    )
    assert LensValidation("l", False, [ok, unsure, bad], {}, {}).verdict == "fail"
    assert LensValidation("l", True, [ok], {}, {}).exit_code == 0
    assert overall_verdict(["pass", "inconclusive", "pass"]) == "inconclusive"
    # reports written before verdicts existed: passed alone
    assert verdict_of({"passed": True}) == "pass"
    assert verdict_of({"comparisons": [{"passed": True}, {"passed": False}]}) == "fail"


def test_a_catalog_run_exits_with_its_most_serious_entry():
    from camval.scale.tasks import INTERNAL_ERROR, run_exit_code

    assert run_exit_code([0, 3, 0]) == 3  # inconclusive, nothing failed
    assert run_exit_code([3, 1, 0]) == 1  # a failure outranks an inconclusive entry
    assert run_exit_code([1, 2]) == 2  # a bad input outranks a failure
    assert run_exit_code([2, INTERNAL_ERROR, 1]) == INTERNAL_ERROR == 4
    assert run_exit_code([]) == 0

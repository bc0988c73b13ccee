"""A small version of `granular stress`, so that it cannot rot: every case at small N."""

import json

import pytest

from granular.stress import MEASURED_PLATEAUS, cases, plateau_noise, relaxation_rate, run_stress

QUICK = [c.name for c in cases(quick=True)]


def test_every_case_passes_small_and_writes_a_report(tmp_path):
    """All cases but the long cooling at N = 200 (near_jammed_start has its own N = 500)."""
    names = [name for name in QUICK if name != "cooling_many_decades"]
    outcomes = run_stress(tmp_path, quick=True, names=names, n=200)
    assert [o.name for o in outcomes] == names
    for o in outcomes:
        assert o.passed, f"{o.name}: {o.text}"
    report = (tmp_path / "stress.md").read_text()
    assert report.count("**PASS**") == len(names) and "collapse_without_tc" in report and "against f64" in report
    assert "R/T = " in report and "against the measured 1 " in report  # beta_1_elastic: equipartition
    assert len(json.loads((tmp_path / "stress.json").read_text())) == len(names)


def test_cooling_many_decades_keeps_the_measured_plateau(tmp_path):
    """Six decades of cooling (quick) at N = 1000, rescaled on the way: R/T averaged over the
    settled part (s = 18 to 50) against the plateau measured by `granular validate`, within 3
    times the noise of that average (2.1 % of R/T here, stress.plateau_noise, and the
    reference's 0.75 %): the check detects (95 %) a plateau 11 % off; unlike the 15 % it
    allowed around the Maxwellian r, it fails r itself (10.5 % above the measured plateau)."""
    (outcome,) = run_stress(tmp_path, quick=True, names=["cooling_many_decades"], n=1000)
    assert outcome.passed, outcome.text
    assert "T fell by 6" in outcome.text and "against the measured 1.864" in outcome.text
    reference, error = MEASURED_PLATEAUS[(0.5, 0.0)]
    noise = plateau_noise(reference, 1000, relaxation_rate(0.5, 0.0, 0.4), 32.0)
    maxwellian = outcome.figures["ratio_theory"]
    assert abs(maxwellian - reference) > 3 * (noise ** 2 + error ** 2) ** 0.5  # r itself would fail


def test_every_case_has_a_unique_name():
    names = [c.name for c in cases(quick=False)]
    assert len(names) == len(set(names)) == 16


@pytest.mark.parametrize("n, rate, window, measured", [(1000, relaxation_rate(0.9, 0.0, 0.4), 40, 0.0188),
                                                       (1000, relaxation_rate(0.5, 1.0, 0.4), 30, 0.0109)])
def test_plateau_noise_matches_the_spread_over_seeds(n, rate, window, measured):
    """The noise model of the plateau checks against the spread of R/T / r over 64 seeds
    (tests/power/references.py plateau, windows 40 and 30): within 15 %."""
    assert plateau_noise(1.0, n, rate, window) == pytest.approx(measured, rel=0.15)

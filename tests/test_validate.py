"""`granular validate` in miniature: every section's jobs run (tiny boxes, two seeds) and
its report is written; the estimators it relies on recover known answers."""

import dataclasses
import json
import math

import numpy as np
import pytest

from granular.cumulants import CUMULANT_NAMES
from granular.validation import engines, figures, non_gaussian, rates, ratio, shear
from granular.validation.jobs import homogeneity, run_job
from granular.validation.report import SECTIONS, write_report


def test_homogeneity_index_is_one_for_a_uniform_gas_and_large_for_a_cluster():
    rng = np.random.default_rng(3)
    n, L = 20000, 50.0
    v = rng.normal(size=(n, 3))
    density, flow = homogeneity(rng.uniform(0, L, size=(n, 3)), v, L)
    assert abs(density - 1) < 0.2 and abs(flow - 1) < 0.2
    clustered = rng.uniform(0, L / 3, size=(n, 3))          # everything in a corner
    assert homogeneity(clustered, v, L)[0] > 10
    shear = v + 2.0 * np.sin(2 * math.pi * rng.uniform(0, L, size=(n, 1)) / L)  # not tied to position
    positions = rng.uniform(0, L, size=(n, 3))
    vortex = v.copy()
    vortex[:, 0] += 2.0 * np.sin(2 * math.pi * positions[:, 1] / L)           # a shear mode
    assert homogeneity(positions, vortex, L)[1] > 5
    assert abs(homogeneity(positions, shear, L)[1] - 1) < 0.3


def test_initial_slope_recovers_a_known_rate():
    s = np.linspace(0, 0.3, 16)
    curve = 1 - 0.2 * s + 0.05 * s ** 2
    noisy = curve + np.random.default_rng(1).normal(scale=1e-4, size=s.size) * (s > 0)
    assert rates._initial_slope(s, noisy, curve, -0.2) == pytest.approx(-0.2, abs=2e-3)


SPIN_CUMULANTS = tuple(name for name in CUMULANT_NAMES if name != "cumulant_a20")


def _tiny(jobs, groups=2, seeds=2, n=250, extra=()):
    """The first ``groups`` groups with ``seeds`` seeds each, in boxes of ``n`` spheres."""
    chosen, names = [], []
    for job in jobs:
        if job.group not in names:
            if len(names) == groups:
                continue
            names.append(job.group)
        if job.seed <= seeds:
            chosen.append(dataclasses.replace(job, overrides=job.overrides + (f"system.n={n}",) + tuple(extra)))
    return chosen


CASES = {
    "figures": (figures, lambda: _tiny(figures.jobs(True), groups=3, extra=("run.until_time=300",))),
    "initial_rates": (rates, lambda: _tiny(rates.rate_jobs(True), n=400)),
    "ratio": (ratio, lambda: _tiny(ratio.jobs(True), extra=("run.until_collisions_per_particle=30",))),
    "enskog": (rates, lambda: _tiny(rates.enskog_jobs(True), groups=3)),
    "cumulants": (non_gaussian, lambda: _tiny(non_gaussian.jobs(True), groups=2, n=500,
                                              extra=("run.until_collisions_per_particle=3",))),
    "engines": (engines, lambda: _tiny(engines.jobs(True), groups=3, n=108,
                                        extra=("run.until_collisions_per_particle=2",))),
    "shear": (shear, lambda: _tiny(shear.jobs(True), groups=2, n=500, extra=("run.until_collisions_per_particle=8",))),
}


@pytest.mark.parametrize("name", list(CASES))
def test_each_section_runs_and_reports(name, tmp_path):
    section = next(s for s in SECTIONS if s.name == name)
    jobs = CASES[name][1]()
    results = [run_job(j) for j in jobs]
    for r in results:
        assert r["error"] is None
        spinless = not np.any(r["rows"]["temperature_rotational"])
        for key, v in r["rows"].items():  # the spin cumulants are undefined (NaN) in a gas without spins
            assert np.all(np.isfinite(v)) or (spinless and key in SPIN_CUMULANTS), key
        json.dumps(r)                                   # plain data, as runs.jsonl needs
    markdown, headline = section.report(results, len(jobs) + 1, tmp_path)
    assert markdown.startswith("## ") and "Incomplete: " in markdown and "|---|" in markdown
    assert headline and "nan" not in headline.lower()
    for png in (p.split("](")[1].rstrip(")") for p in markdown.splitlines() if p.startswith("![")):
        assert (tmp_path / png).stat().st_size > 10000
    # a report of nothing says so instead of failing
    assert "No runs" in section.report([], len(jobs), tmp_path)[0] or "not finished" in section.report([], 1, tmp_path)[0]


def test_the_report_is_written_with_what_has_finished(tmp_path):
    chosen = [s for s in SECTIONS if s.name == "enskog"]
    jobs = _tiny(rates.enskog_jobs(True), groups=2)
    results = {r["key"]: r for r in (run_job(j) for j in jobs[:3])}
    write_report(tmp_path, chosen, {"enskog": jobs}, results, quick=True, started=0.0, finished=False)
    text = (tmp_path / "validation.md").read_text()
    assert "**not finished**" in text and "3 of 4 runs" in text and (tmp_path / "enskog.png").exists()


def test_bad_arguments_are_refused_before_anything_runs(tmp_path, capsys):
    from granular.cli import main

    assert main(["validate", "--workers", "0", "--out", str(tmp_path / "v")]) == 2
    assert "--workers" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["validate", "--section", "figurse", "--out", str(tmp_path / "v")])
    assert exc.value.code == 2
    assert not (tmp_path / "v").exists()

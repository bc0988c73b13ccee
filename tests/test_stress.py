"""A small version of `granular stress`, so that it cannot rot: a few cases at small N."""

import json

from granular.stress import cases, run_stress


def test_quick_stress_cases_pass_and_write_a_report(tmp_path):
    names = ["cooling_many_decades", "beta_-1", "huge_spins", "collapse_without_tc", "f32_against_f64"]
    outcomes = run_stress(tmp_path, quick=True, names=names, n=200)
    assert [o.name for o in outcomes] == names
    for o in outcomes:
        assert o.passed, f"{o.name}: {o.text}"
    report = (tmp_path / "stress.md").read_text()
    assert "PASS" in report and "collapse_without_tc" in report and "against f64" in report
    assert len(json.loads((tmp_path / "stress.json").read_text())) == len(names)


def test_every_case_has_a_unique_name():
    names = [c.name for c in cases(quick=False)]
    assert len(names) == len(set(names)) >= 13

"""A tiny version of the run-time-against-error study, so that it cannot rot (seconds)."""

import json
import math

from granular.runner import Cluster
from granular.tradeoff import Setting, pareto, run_tradeoff


def test_tiny_tradeoff_writes_its_report(tmp_path):
    settings = [Setting("edmd"), Setting("stepped", "mutual", 1.0), Setting("stepped", "exact", 1.0, "f32")]
    study = run_tradeoff(tmp_path, quick=True, cluster=Cluster(workers=1), seeds=2, n=300, temperature_ratio=0.1,
                         settings=settings)
    for name in ("tradeoff.json", "tradeoff.md", "tradeoff.png"):
        assert (tmp_path / name).stat().st_size > 0
    saved = json.loads((tmp_path / "tradeoff.json").read_text())
    assert len(saved["runs"]) == 6 and all(r["finished"] for r in saved["runs"])
    rows = {r["setting"]: r for r in saved["analysis"]["rows"]}
    assert set(rows) == {"edmd", "stepped mutual 1", "stepped exact 1 f32"}
    for row in rows.values():
        assert row["wall_seconds"]["median"] > 0
        for key in ("error_T", "error_ratio", "error_s_stop", "error_error"):
            assert math.isfinite(row[key]["mean"]) and row[key]["mean"] >= 0, (row["setting"], key)
        assert math.isfinite(row["largest_overlap"])
    assert math.isfinite(rows["stepped mutual 1"]["paired_error"]["mean"])
    assert saved["analysis"]["recommendation"]["why"]
    report = (tmp_path / "tradeoff.md").read_text()
    assert "| edmd |" in report and "| stepped exact 1 f32 |" in report and "Recommended" in report
    assert study["analysis"]["noise_floor"]["count"] == 2


def test_pareto_front():
    assert pareto([(1, 3), (2, 2), (3, 3), (4, 1)]) == [True, True, False, True]

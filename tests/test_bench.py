"""A tiny version of `granular bench`, so that it cannot rot: N = 500, one repeat."""

import json
import math
import subprocess
import sys
from pathlib import Path

from granular.bench import FULL, QUICK, SECTIONS, Plan, run_bench, throughput_points

ROOT = Path(__file__).resolve().parent.parent

TINY = Plan(repeats=1, repeats_stepped=1, features_repeats=1, features_repeats_stepped=1,
            n_fixed=500, edmd_n=(500,), stepped_n=(500,), edmd_phi=(0.3,), stepped_phi=(),
            edmd_work=2000, stepped_work=500, features_edmd_work=2000, features_n=500,
            features_stepped=False, frame_size=(64, 48), movie=False, analysis_frame_n=2000)


def positive(stats: dict) -> bool:
    return all(math.isfinite(x) and x > 0 for x in (stats["median"], stats["min"], stats["max"], *stats["values"]))


def test_tiny_bench_writes_json_markdown_and_plot(tmp_path):
    data = run_bench(tmp_path, plan=TINY, echo=False)
    saved = json.loads((tmp_path / "bench.json").read_text())
    assert saved["status"] == "complete" and saved["sections"] == list(SECTIONS)
    for key in ("cpu", "cores", "os", "python", "taichi", "arch", "precision"):
        assert saved["machine"][key], key
    # the tests run Taichi on the CPU (conftest.py): the backend as --arch names it
    assert saved["machine"]["arch"] == "cpu" and saved["machine"]["precision"] == "f64"

    through = saved["throughput"]["measurements"]
    assert {(m["engine"], m["settings"]["grid"]) for m in through} == {("edmd", "n"), ("stepped", "n"), ("edmd", "phi")}
    # every point timed bare and through the path of `granular run`, with their paired ratio
    assert sorted(m["path"] for m in through) == ["bare"] * 3 + ["run"] * 3
    for m in through:
        if m["path"] == "run":
            assert positive(m["settings"]["run_over_bare"]) and len(m["engine_seconds"]) == 1
            assert 0 < m["engine_seconds"][0] <= m["wall_seconds"][0]
    for m in through:
        assert m["repeats"] == 1 and positive(m["collisions_per_second"])
        assert ("particle_steps_per_second" in m) == (m["engine"] == "stepped")
        if m["engine"] == "stepped":
            assert positive(m["particle_steps_per_second"])

    features = saved["features"]["measurements"]
    rows = {(m["feature"], m["variant"]) for m in features}
    assert rows == {(f, v) for f in ("spins", "friction", "tc", "snapshots", "rendering", "analysis")
                    for v in ("off", "idle", "on")}
    for m in features:
        assert positive(m["collisions_per_second"]) and positive(m["relative_to_off"]), m["label"]
        observes = m["variant"] == "on" and m["feature"] in ("snapshots", "rendering", "analysis")
        assert (sum(m["observations"]) > 0) == observes, m["label"]
    assert not (tmp_path / "features_scratch").exists()
    assert data["throughput"] == saved["throughput"]

    report = (tmp_path / "bench.md").read_text()
    assert "## Throughput" in report and "## Cost of the optional features" in report
    assert "| granular run: M collisions/s | run / bare |" in report
    assert "| rendering | edmd |" in report and "| analysis | edmd |" in report
    frame = saved["features"]["analysis_frame"]
    assert frame["n"] == 2000 and positive(frame["seconds"]) and positive(frame["cpu_seconds"])
    assert "One analysis frame at N = 2000" in report
    assert (tmp_path / "throughput.png").stat().st_size > 10_000


def test_bad_arguments_exit_2_with_one_line():
    for args, message in ((["--only", "speed"], "unknown bench section 'speed'"),
                          (["--repeats", "0"], "--repeats must be at least 1")):
        result = subprocess.run([sys.executable, "-m", "granular.cli", "bench", *args], cwd=ROOT,
                                capture_output=True, text=True)
        assert result.returncode == 2
        assert result.stderr.strip().splitlines() == [result.stderr.strip()] and message in result.stderr


def test_the_full_grid_spans_the_issue_and_quick_is_smaller():
    """N from 1e3 to 1e6 and phi from 0.05 to 0.45, for both engines."""
    points = throughput_points(FULL)
    for kind in ("edmd", "stepped"):
        ns = [n for k, n, _, grid in points if k == kind and grid == "n"]
        phis = [phi for k, _, phi, grid in points if k == kind and grid == "phi"]
        assert min(ns) == 1_000 and max(ns) == 1_000_000
        assert min(phis) == 0.05 and max(phis) == 0.45
    assert len(throughput_points(QUICK)) < len(points) and QUICK.left_out

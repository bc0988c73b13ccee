"""A tiny version of `granular bench`, so that it cannot rot: N = 500, one repeat."""

import json
import math
import subprocess
import sys
from pathlib import Path

from granular.studies.bench import FULL, QUICK, SECTIONS, Plan, run_bench, throughput_points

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


def test_the_full_grid_spans_the_goals_and_quick_is_smaller():
    """N from 1e3 to 1e6 and phi from 0.05 to 0.45, for both engines."""
    points = throughput_points(FULL)
    for kind in ("edmd", "stepped"):
        ns = [n for k, n, _, grid in points if k == kind and grid == "n"]
        phis = [phi for k, _, phi, grid in points if k == kind and grid == "phi"]
        assert min(ns) == 1_000 and max(ns) == 1_000_000
        assert min(phis) == 0.05 and max(phis) == 0.45
    assert len(throughput_points(QUICK)) < len(points) and QUICK.left_out


def _cells(markdown: str, first: str) -> list[list[str]]:
    """The rows of the report's tables whose first cell is ``first``, as lists of cells."""
    return [[c.strip() for c in line.strip().strip("|").split("|")] for line in markdown.splitlines()
            if line.startswith(f"| {first} |")]


def test_the_reported_rates_and_ratios_are_those_of_the_repeats(tmp_path, monkeypatch):
    """bench's aggregation on synthetic repeats (5 per measurement, rates spread by a factor 2):
    collisions/s and particle-steps/s as the median, min and max over repeats of
    collisions / wall and steps N / wall; run / bare and on / off as the median (min, max) over
    repeats k of rate_k / rate_k(other), as bench.json and as the tables of bench.md print
    them; and the plotted throughput points and their min-max bars. All computed here by numpy
    from the raw repeats; a ratio or median over all repeats but the last fails."""
    import matplotlib.figure
    import numpy as np
    from matplotlib.container import ErrorbarContainer

    from granular.studies.bench import Measurement, markdown, paired_ratio, throughput_figure

    rng = np.random.default_rng(11)
    repeats = 5

    def measured(section, engine, n, **kwargs):
        m = Measurement(section, engine, n, 0.3, **kwargs)
        m.collisions = [int(x) for x in rng.integers(10_000, 20_000, size=repeats)]
        m.wall_seconds = list(rng.uniform(0.5, 1.0, size=repeats))
        m.steps = [int(x) for x in rng.integers(100, 200, size=repeats)] if engine == "stepped" else [0] * repeats
        m.observations = [0] * repeats if kwargs.get("variant") != "on" else [3] * repeats
        return m

    throughput = []
    for engine in ("edmd", "stepped"):
        for n in (500, 4000):
            settings = {"grid": "n", "collisions_per_repeat": 100}
            bare = measured("throughput", engine, n, label=f"{engine} {n}", settings=dict(settings))
            run = measured("throughput", engine, n, label=f"{engine} {n}", path="run", settings=dict(settings))
            run.settings["run_over_bare"] = paired_ratio(run.to_json(), bare.to_json())
            throughput += [bare.to_json(), run.to_json()]
    features = [measured("features", "edmd", 500, label=v, feature="spins", variant=v).to_json()
                for v in ("off", "idle", "on")]
    for m in features:
        m["relative_to_off"] = paired_ratio(m, features[0])
    mc = {"cpu": "test", "cores_usable": 2, "cores": 2, "os": "linux", "python": "3", "taichi": "1.7.4", "arch": "x64",
          "precision": "f64", "load_average_at_start": [1.0]}
    data = {"command": "granular bench", "status": "complete", "wall_seconds": 60.0, "machine": mc, "timing": "t",
            "plan": {}, "throughput": {"gas": "g", "measurements": throughput},
            "features": {"gas": "g", "measurements": features}}

    def stats(values):
        v = np.array(values, dtype=float)
        return np.median(v), v.min(), v.max()

    rate = lambda m: np.array(m["collisions"]) / np.array(m["wall_seconds"])
    for m in throughput + features:
        assert np.allclose([m["collisions_per_second"][k] for k in ("median", "min", "max")], stats(rate(m)), rtol=1e-12)
        if m["engine"] == "stepped":
            ps = np.array(m["steps"]) * m["n"] / np.array(m["wall_seconds"])
            assert np.allclose([m["particle_steps_per_second"][k] for k in ("median", "min", "max")], stats(ps),
                               rtol=1e-12)
    text = markdown(data)
    rows = _cells(text, "edmd") + _cells(text, "stepped")
    assert len(rows) == 4
    by_key = {(m["engine"], m["n"], m.get("path", "bare")): m for m in throughput}
    fmt = lambda s: f"{s[0] / 1e6:.3f} ({s[1] / 1e6:.3f}-{s[2] / 1e6:.3f})"
    for cells in rows:
        bare, run = by_key[cells[0], int(cells[1]), "bare"], by_key[cells[0], int(cells[1]), "run"]
        assert cells[3] == fmt(stats(rate(bare))) and cells[4] == fmt(stats(rate(run)))
        assert cells[5] == "{:.3f} ({:.3f}-{:.3f})".format(*stats(rate(run) / rate(bare)))
        if cells[0] == "stepped":
            assert cells[6] == fmt(stats(np.array(bare["steps"]) * bare["n"] / np.array(bare["wall_seconds"])))
    (spins,) = _cells(text, "spins")
    off, idle, on = features
    assert spins[2:5] == [fmt(stats(rate(m))) for m in features]
    assert spins[5:7] == ["{:.3f} ({:.3f}-{:.3f})".format(*stats(rate(m) / rate(off))) for m in (idle, on)]
    wall_off = np.median(off["wall_seconds"]) * np.median(on["collisions"]) / np.median(off["collisions"])
    cost = 1e3 * (np.median(on["wall_seconds"]) - wall_off) / 3
    assert spins[7].startswith(f"{cost:.1f} ms")

    caught, save = [], matplotlib.figure.Figure.savefig
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig",
                        lambda self, *a, **k: (caught.append(self), save(self, *a, **k))[1])
    throughput_figure(throughput, mc, tmp_path / "throughput.png")
    drawn = [c for c in caught[0].axes[0].containers if isinstance(c, ErrorbarContainer)]
    assert len(drawn) == 5
    want = {"edmd: collisions/s": ("edmd", "bare", rate), "edmd through granular run": ("edmd", "run", rate),
            "stepped (exact): collisions/s": ("stepped", "bare", rate),
            "stepped through granular run": ("stepped", "run", rate),
            "stepped (exact): particle-steps/s": ("stepped", "bare",
                                                  lambda m: np.array(m["steps"]) * m["n"] / np.array(m["wall_seconds"]))}
    for c in drawn:
        engine, route, f = want[c.get_label()]
        x, y = c.lines[0].get_xydata().T
        assert list(x) == [500, 4000]
        expected = np.array([stats(f(by_key[engine, n, route])) for n in (500, 4000)])
        assert np.allclose(y, expected[:, 0], rtol=1e-12)
        bars = np.array([[s[0, 1], s[1, 1]] for s in c.lines[2][0].get_segments()])
        assert np.allclose(bars, expected[:, 1:], rtol=1e-12)

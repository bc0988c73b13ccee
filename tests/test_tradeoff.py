"""A tiny version of the run-time-against-error study, so that it cannot rot (seconds)."""

import json
import math

import pytest

from granular.studies.runner import Cluster
from granular.studies.tradeoff import Setting, pareto, run_tradeoff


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


def _synthetic_runs(rng, settings, seeds=4):
    """Raw records of the study (what run_one returns), made up: T(s), R(s) at slightly uneven
    s, wall times and counters."""
    import numpy as np

    runs = []
    for st in settings:
        for seed in range(1, seeds + 1):
            s = np.concatenate([[0.0], np.cumsum(rng.uniform(0.45, 0.6, size=24))])
            T = np.exp(-0.12 * s + rng.normal(scale=0.03, size=s.size) * (s > 0))
            R = T * (1 + 0.5 * (1 - np.exp(-0.3 * s))) * np.exp(rng.normal(scale=0.03, size=s.size) * (s > 0))
            counters = {} if st.engine == "edmd" else dict(
                steps=int(rng.integers(100, 200)), rounds=int(rng.integers(200, 400)),
                list_rebuilds=int(rng.integers(5, 20)), collisions_per_round=float(rng.uniform(10, 20)),
                skin=float(rng.uniform(0.1, 0.2)), neighbour_capacity=64, serial_collisions=int(rng.integers(0, 9)))
            runs.append(dict(setting=st.name, seed=seed, wall_seconds=float(rng.uniform(1, 3)), build_seconds=0.1,
                             collisions=int(rng.integers(5000, 6000)), finished=True,
                             s_stop=float(rng.uniform(10, 12)), s=s.tolist(), T=T.tolist(), R=R.tolist(),
                             largest_overlap=float(rng.uniform(0, 1e-9)), counters=counters,
                             violations=int(rng.integers(0, 3)), repairs=int(rng.integers(0, 3))))
    return runs


def test_the_study_points_are_those_of_the_runs(tmp_path, monkeypatch):
    """analyse on made-up raw records (4 seeds of edmd and two stepped settings): every run's
    errors against the leave-one-out edmd mean on the common grid, their mean and standard
    deviation over seeds per setting, the paired errors, wall-time medians, collisions/s, the
    drift of T at the end, and the points of the Pareto plot (wall median, error mean) are the
    numbers computed here by numpy from the records; a mean over all seeds but the last fails."""
    import matplotlib.figure
    import numpy as np
    from dataclasses import asdict
    from matplotlib.container import ErrorbarContainer

    from granular.studies.tradeoff import Task, analyse, write_figure

    rng = np.random.default_rng(4)
    settings = [Setting("edmd"), Setting("stepped", "exact", 1.0), Setting("stepped", "mutual", 2.0)]
    runs = _synthetic_runs(rng, settings)
    task = Task(n=300, chunk=0.5)
    a = analyse(task, settings, runs)

    grid = np.arange(0.0, min(r["s"][-1] for r in runs) + 1e-9, 0.5)
    curve = {(r["setting"], r["seed"]): (np.exp(np.interp(grid, r["s"], np.log(r["T"]))),
                                         np.interp(grid, r["s"], np.array(r["R"]) / np.array(r["T"]))) for r in runs}
    edmd = {r["seed"]: r for r in runs if r["setting"] == "edmd"}

    def errors(T, ratio, stop, T_ref, ratio_ref, stop_ref):
        e = [np.sqrt(np.mean((T / T_ref - 1) ** 2)), np.sqrt(np.mean((ratio / ratio_ref - 1) ** 2)),
             abs(stop / stop_ref - 1)]
        return e + [max(e)]

    assert np.allclose(a["grid"], grid)
    for st in settings:
        mine = [r for r in runs if r["setting"] == st.name]
        ens, paired = [], []
        for r in mine:
            others = [k for k in edmd if k != r["seed"]]
            T_ref = np.mean([curve["edmd", k][0] for k in others], axis=0)
            ratio_ref = np.mean([curve["edmd", k][1] for k in others], axis=0)
            stop_ref = np.mean([edmd[k]["s_stop"] for k in others])
            ens.append(errors(*curve[st.name, r["seed"]], r["s_stop"], T_ref, ratio_ref, stop_ref))
            if st.engine != "edmd":
                paired.append(errors(*curve[st.name, r["seed"]], r["s_stop"], *curve["edmd", r["seed"]],
                                     edmd[r["seed"]]["s_stop"]))
        ens = np.array(ens)
        (row,) = [x for x in a["rows"] if x["setting"] == st.name]
        for j, key in enumerate(("T", "ratio", "s_stop", "error")):
            assert row[f"error_{key}"]["mean"] == pytest.approx(ens[:, j].mean(), rel=1e-12), (st.name, key)
            assert row[f"error_{key}"]["std"] == pytest.approx(ens[:, j].std(ddof=1), rel=1e-9), (st.name, key)
            if paired:
                assert row[f"paired_{key}"]["mean"] == pytest.approx(np.mean(np.array(paired)[:, j]), rel=1e-12)
        wall = np.array([r["wall_seconds"] for r in mine])
        assert [row["wall_seconds"][k] for k in ("median", "min", "max")] == pytest.approx(
            [np.median(wall), wall.min(), wall.max()], rel=1e-12)
        rate = np.array([r["collisions"] / r["wall_seconds"] for r in mine])
        assert row["collisions_per_second"]["median"] == pytest.approx(np.median(rate), rel=1e-12)
        mean_T = np.mean([curve[st.name, r["seed"]][0] for r in mine], axis=0)
        edmd_T = np.mean([curve["edmd", k][0] for k in edmd], axis=0)
        assert row["drift_T_end"] == pytest.approx(mean_T[-1] / edmd_T[-1] - 1, rel=1e-9, abs=1e-15)
        assert np.allclose(a["mean_curves"][st.name]["T"], mean_T, rtol=1e-12)
        if st.engine != "edmd":
            assert row["counters"]["steps"] == pytest.approx(np.mean([r["counters"]["steps"] for r in mine]))

    caught, save = [], matplotlib.figure.Figure.savefig
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig",
                        lambda self, *a, **k: (caught.append(self), save(self, *a, **k))[1])
    write_figure(tmp_path, dict(analysis=a, task=asdict(task), mode="test", machine="test"))
    points = [c.lines[0].get_xydata()[0] for c in caught[0].axes[0].containers if isinstance(c, ErrorbarContainer)]
    assert np.allclose(points, [[r["wall_seconds"]["median"], r["error_error"]["mean"]] for r in a["rows"]], rtol=1e-12)
    for (x, y), st in zip(points, settings):
        mine = [r for r in runs if r["setting"] == st.name]
        assert x == pytest.approx(np.median([r["wall_seconds"] for r in mine]), rel=1e-12)

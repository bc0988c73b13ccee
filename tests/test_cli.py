"""The `granular run` command end to end: outputs, exit codes, bad scenes, interrupted runs."""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import pytest

from granular.observers.energy_log import read_energy_log

from conftest import scene_text

ROOT = Path(__file__).resolve().parent.parent


def granular(*args, cwd=ROOT, **kwargs):
    return subprocess.run([sys.executable, "-m", "granular.cli", *args], cwd=cwd, capture_output=True,
                          text=True, **kwargs)


@pytest.fixture
def tiny_scene(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text('description = "tiny"\n' + scene_text(n=400, phi=0.1, e=0.8, beta=0.2,
                                                          until="until_collisions_per_particle = 6.0"))
    return path


def test_run_writes_log_plot_and_summary(tiny_scene, tmp_path):
    out = tmp_path / "out"
    result = granular("run", str(tiny_scene), "--out", str(out), "--set", "collision.tc=1e-4", "--quiet")
    assert result.returncode == 0, result.stderr
    summary = json.loads((out / "summary.json").read_text())
    for key in ("engine", "n", "collisions", "collisions_per_particle", "wall_seconds", "collisions_per_second",
                "temperature_translational", "temperature_rotational", "ratio", "ratio_theory"):
        assert key in summary
    assert summary["engine"] == "edmd" and summary["n"] == 400
    assert summary["collisions_per_particle"] >= 6.0
    assert abs(summary["energy_balance_relative_error"]) < 1e-12
    assert (out / "energy.png").stat().st_size > 10_000
    log = read_energy_log(out / "log.h5")
    s = log["collisions_per_particle"]
    assert s[0] == 0 and s[-1] >= 6.0
    assert (s[1:] - s[:-1]).max() <= 1.0 + 1e-9  # at least once per collision per particle
    with h5py.File(out / "log.h5", "r") as f:
        assert "h5md" in f and "observables" in f and "parameters" in f
        assert "tc = " not in f["parameters"].attrs["scene_toml"]  # the TOML verbatim, before --set
        assert list(f["observables/temperature_translational"].keys()) >= ["step", "time", "value"]


def test_bad_scene_exits_2_and_writes_nothing(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(scene_text().replace("normal_restitution = 0.9", "normal_restitution = 1.4"))
    out = tmp_path / "never"
    result = granular("run", str(bad), "--out", str(out))
    assert result.returncode == 2
    assert "collision.normal_restitution = 1.4 is out of range: allowed 0 <= value <= 1" in result.stderr
    assert "Traceback" not in result.stderr
    assert not out.exists()
    result = granular("run", str(bad), "--out", str(out), "--set", "collision.normal_restitution=0.5",
                      "--set", "system.packing_fractoin=0.2")
    assert result.returncode == 2 and "did you mean 'packing_fraction'" in result.stderr
    assert not out.exists()


def test_an_interrupted_run_leaves_a_readable_log(tiny_scene, tmp_path):
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "granular.cli", "run", str(tiny_scene), "--out", str(out),
                             "--quiet", "--set", "run.until_collisions_per_particle=100000"],
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 120
        while time.time() < deadline:
            time.sleep(1.0)
            try:
                if len(read_energy_log(out / "log.h5")["time"]) > 20:
                    break
            except (OSError, KeyError, FileNotFoundError):
                pass
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    log = read_energy_log(out / "log.h5")
    assert len(log["time"]) > 20
    assert log["temperature_translational"][-1] < log["temperature_translational"][0]


def test_temperature_ratio_stop_without_observers():
    """until_temperature_ratio is checked at regular points even when nothing is logged."""
    from granular.run import build_simulation

    from conftest import make_scene

    scene = make_scene(n=300, e=0.5, until="until_temperature_ratio = 0.01")
    sim = build_simulation(scene, out_dir=None)
    sim.run()
    assert sim.stop_reason == "until_temperature_ratio"
    T = sim.observables()["temperature_translational"]
    assert 0.003 < T <= 0.01

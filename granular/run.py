"""``granular run``: a scene in, a log, a plot and a summary out.

Nothing is written before the scene has been checked; outputs go to ``renders/<scene>/``
unless ``--out`` says otherwise: ``log.h5`` (H5MD energy log), ``energy.png``,
``summary.json``, ``snapshots.h5md`` for scenes with ``[snapshots]`` (H5MD particles, which
MDAnalysis reads), and the movie and stills for scenes with ``[render]``.
"""

from __future__ import annotations

import json
import math
import platform
import sys
from pathlib import Path

from . import __version__, theory
from .scene import Scene
from .triggers import AnyOf, EveryCollisions, LogSpacedTime

RENDERS = Path("renders")

_taichi_arch = None


class NoDevice(RuntimeError):
    """The scene asks for a GPU that this machine does not have."""


def init_taichi(arch: str = "cpu") -> None:
    """Initialise Taichi once per process, f64 by default, on the named arch.

    ``gpu`` means CUDA explicitly: ``ti.gpu`` can silently pick a software Vulkan device.
    """
    global _taichi_arch
    import taichi as ti

    if _taichi_arch is not None:
        if _taichi_arch != arch:
            raise RuntimeError(f"Taichi already runs on {_taichi_arch}; cannot switch to {arch} in one process")
        return
    target = ti.cpu if arch == "cpu" else ti.cuda
    ti.init(arch=target, default_fp=ti.f64, offline_cache=True, log_level=ti.WARN)
    if ti.lang.impl.current_cfg().arch != target:  # Taichi falls back to the CPU silently
        ti.reset()
        raise NoDevice("engine.arch = 'gpu' needs a CUDA device, and Taichi found none here; "
                       "use --arch cpu")
    _taichi_arch = arch


def mean_free_time0(scene: Scene) -> float:
    return theory.mean_free_time(scene.system.packing_fraction, scene.initial.temperature_translational)


def log_trigger(scene: Scene) -> AnyOf:
    """Log-spaced in time (decades of cooling) and at least once per collision per particle."""
    lg = scene.log
    return AnyOf((LogSpacedTime(lg.first_time * mean_free_time0(scene), lg.points_per_decade),
                  EveryCollisions(lg.every_collisions_per_particle)))


def build_simulation(scene: Scene, out_dir: Path | None, progress: bool = False):
    """State, engine and observers for a scene (Taichi must be initialised)."""
    from .engines import make_engine
    from .initial import make_initial_state, melt_collisions
    from .observers.progress import Progress
    from .simulation import Simulation

    orientation = bool(scene.render is not None and scene.render.orientation_marker)
    state = make_initial_state(scene, orientation=orientation)
    engine = make_engine(scene.engine.kind, state, scene)
    observers = []
    if out_dir is not None:
        from .observers.energy_log import EnergyLog

        extra = {"taichi_arch": scene.engine.arch, "python": platform.python_version(),
                 "machine": platform.machine(), "processor": platform.processor() or "unknown",
                 "melt_collisions_per_particle": melt_collisions(scene)}
        observers.append(EnergyLog(out_dir / "log.h5", scene, log_trigger(scene), extra_parameters=extra))
        if scene.snapshots is not None:
            from .observers.snapshots import Snapshots

            sn = scene.snapshots
            parts = []
            if sn.every_collisions_per_particle is not None:
                parts.append(EveryCollisions(sn.every_collisions_per_particle))
            if sn.points_per_decade is not None:
                parts.append(LogSpacedTime(scene.log.first_time * mean_free_time0(scene), sn.points_per_decade))
            # a file of its own: MDAnalysis reads /observables by snapshot frame number
            observers.append(Snapshots(out_dir / "snapshots.h5md", scene, AnyOf(tuple(parts)), scene.system.n))
        if scene.render is not None:
            from .render.observer import make_render_observers

            observers.extend(make_render_observers(scene, out_dir))
    if progress:
        observers.append(Progress(scene, log_trigger(scene)))
    return Simulation(scene=scene, state=state, engine=engine, observers=observers)


def summary_of(sim) -> dict:
    """The numbers a user (or a script) wants at the end of a run."""
    scene = sim.scene
    obs = sim.observables()
    c, s = scene.collision, scene.system
    T, R = obs["temperature_translational"], obs["temperature_rotational"]
    T_s, R_s = theory.temperatures_vs_collisions(
        obs["collisions_per_particle"], c.normal_restitution, c.tangential_restitution,
        s.inertia_factor, *sim.initial_temperatures)
    e_now = obs["kinetic_energy_translational"] + obs["kinetic_energy_rotational"]
    e0 = 1.5 * s.n * sum(sim.initial_temperatures)
    ratio_theory = sim.ratio_theory
    return {
        "scene": scene.name,
        "engine": sim.engine.name,
        "arch": scene.engine.arch,
        "n": s.n,
        "packing_fraction": s.packing_fraction,
        "seed": s.seed,
        "stop_reason": sim.stop_reason,
        "time": obs["time"],
        "collisions": obs["collisions"],
        "collisions_per_particle": obs["collisions_per_particle"],
        "wall_seconds": sim.wall_seconds,
        "collisions_per_second": obs["collisions"] / sim.wall_seconds if sim.wall_seconds > 0 else math.nan,
        "temperature_translational": T,
        "temperature_rotational": R,
        "ratio": R / T if T > 0 else math.nan,
        "ratio_theory": ratio_theory if math.isfinite(ratio_theory) else None,
        "theory_at_same_collisions": {"temperature_translational": float(T_s), "temperature_rotational": float(R_s)},
        "energy_lost": obs["energy_lost"],
        "energy_balance_relative_error": (e_now + obs["energy_lost"] - e0) / e0,
        "total_momentum": [float(x) for x in obs["total_momentum"]],
        "counters": sim.engine.counters(),
        "version": __version__,
    }


def print_summary(summary: dict, stream=sys.stdout) -> None:
    ratio_theory = summary["ratio_theory"]
    theory_text = f"{ratio_theory:.4g}" if ratio_theory is not None else "inf (spins never change)"
    lines = [
        f"scene {summary['scene']}: engine {summary['engine']}, N = {summary['n']}, stopped at {summary['stop_reason']}",
        f"  t = {summary['time']:.6g}, collisions = {summary['collisions']} "
        f"({summary['collisions_per_particle']:.4g} per particle)",
        f"  wall {summary['wall_seconds']:.3g} s, {summary['collisions_per_second']:.3g} collisions/s",
        f"  T = {summary['temperature_translational']:.6g}, R = {summary['temperature_rotational']:.6g}, "
        f"R/T = {summary['ratio']:.4g} (theory {theory_text})",
        f"  energy balance (E + lost - E0)/E0 = {summary['energy_balance_relative_error']:.2e}",
    ]
    print("\n".join(lines), file=stream)


def run_scene(scene: Scene, out_dir: Path | None, progress: bool = False, quiet: bool = False) -> dict:
    """Run a checked scene; write log.h5, energy.png and summary.json into ``out_dir``."""
    init_taichi(scene.engine.arch)
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
    sim = build_simulation(scene, out_dir, progress=progress)
    sim.run()
    summary = summary_of(sim)
    if out_dir is not None:
        from .observers.energy_log import read_energy_log
        from .plots import energy_figure

        (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        energy_figure(scene, read_energy_log(out_dir / "log.h5"), out_dir / "energy.png")
    if not quiet:
        print_summary(summary)
    return summary

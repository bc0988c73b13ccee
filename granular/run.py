"""``granular run`` and ``granular resume``: a scene in, a log, a plot and a summary out.

Nothing is written before the scene has been checked, and nothing into a folder that holds a
run's outputs unless asked (``overwrite``). Outputs go to ``renders/<scene>/`` unless ``--out``
says otherwise: ``log.h5`` (H5MD energy log), ``energy.png``, ``summary.json``,
``snapshots.h5md`` and/or ``snapshots.gsd`` for scenes with ``[snapshots]`` (H5MD particles,
which MDAnalysis reads; GSD frames, which OVITO, freud and HOOMD read), the movie and stills for
scenes with ``[render]``, and the checkpoints (``checkpoint.ckpt`` and the one before,
``checkpoint.prev.ckpt``) that :func:`resume_run` goes on from (docs/checkpoints.md). The Python
API (:mod:`granular.api`) and the command line run scenes alike: :func:`start_run`, then
:func:`run_simulation`.
"""

from __future__ import annotations

import contextlib
import json
import math
import platform
import sys
import typing
from collections.abc import Sequence
from pathlib import Path

from . import theory
from ._version import __version__
from .device import init_taichi, running_arch
from .checkpoint import Checkpoint, CheckpointError, load_latest
from .outputs import (FAULT_ERRNOS, SpaceReserve, clear_outputs, refuse_existing, write_fault,
                      write_text_safely)
from .scene import Scene, SceneError, load_scene_text
from .triggers import AnyOf, EveryCollisions, LogSpacedTime

if typing.TYPE_CHECKING:
    from .simulation import StopRequest

RENDERS = Path("renders")

def mean_free_time0(scene: Scene) -> float:
    return theory.mean_free_time(scene.system.packing_fraction, scene.initial.temperature_translational)


def log_trigger(scene: Scene) -> AnyOf:
    """Log-spaced in time (decades of cooling) and at least once per collision per particle."""
    lg = scene.log
    return AnyOf((LogSpacedTime(lg.first_time * mean_free_time0(scene), lg.points_per_decade),
                  EveryCollisions(lg.every_collisions_per_particle)))


# seconds of wall time an energy-log point may wait before it is written (observers/energy_log.py)
LOG_WRITE_INTERVAL = 0.25


def state_from_checkpoint(ck: Checkpoint, scene: Scene):
    """A state shaped as the checkpoint's (its values are put back by Engine.restore_state)."""
    from .state import State

    a = ck.arrays
    if "state.position" not in a:  # dsmc: velocities and spins only
        return State.without_positions(a["state.velocity"], a["state.spin"], scene.system.box_length,
                                       scene.system.inertia_factor)
    return State.from_numpy(a["state.position"], a["state.velocity"], a["state.spin"],
                            scene.system.box_length, scene.system.inertia_factor,
                            orientation="state.orientation" in a)


def snapshot_trigger(scene: Scene) -> AnyOf:
    """The ``[snapshots]`` schedule: every so many collisions per particle and/or log-spaced in time."""
    sn = scene.snapshots
    parts = []
    if sn.every_collisions_per_particle is not None:
        parts.append(EveryCollisions(sn.every_collisions_per_particle))
    if sn.points_per_decade is not None:
        parts.append(LogSpacedTime(scene.log.first_time * mean_free_time0(scene), sn.points_per_decade))
    return AnyOf(tuple(parts))


def snapshot_observers(scene: Scene, out_dir: Path, resume: bool = False) -> list:
    """``snapshots.h5md`` and/or ``snapshots.gsd`` (``[snapshots] format``), each a file of its own
    (MDAnalysis reads an H5MD file's /observables by snapshot frame number); ``resume`` attaches
    to the files of the run being resumed."""
    fmt = scene.snapshots.format
    observers = []
    if fmt in ("h5md", "both"):
        from .observers.snapshots import Snapshots

        observers.append(Snapshots(out_dir / "snapshots.h5md", scene, snapshot_trigger(scene), scene.system.n,
                                   resume=resume))
    if fmt in ("gsd", "both"):
        from .observers.gsd_snapshots import GSDSnapshots

        observers.append(GSDSnapshots(out_dir / "snapshots.gsd", scene, snapshot_trigger(scene), resume=resume))
    return observers


def analysis_trigger(scene: Scene) -> AnyOf:
    """The ``[analysis]`` schedule: every so many collisions per particle and/or log-spaced in time."""
    an = scene.analysis
    parts = []
    if an.every_collisions_per_particle is not None:
        parts.append(EveryCollisions(an.every_collisions_per_particle))
    if an.points_per_decade is not None:
        parts.append(LogSpacedTime(scene.log.first_time * mean_free_time0(scene), an.points_per_decade))
    return AnyOf(tuple(parts))


def build_simulation(scene: Scene, out_dir: Path | None, progress: bool = False,
                     resume: Checkpoint | None = None, state=None, wall_times=None):
    """State, engine and observers for a scene (Taichi must be initialised), with checkpoints
    into ``out_dir``; ``resume`` takes up a checkpoint of the same scene instead of a fresh start
    (the outputs in ``out_dir`` are then appended to, cut back to the checkpoint first);
    ``state``, if given, replaces the scene's initial state (the benchmarks start from an
    equilibrated one)."""
    from .engines import make_engine
    from .initial import make_initial_state, melt_collisions
    from .observers.progress import Progress
    from .simulation import CheckpointSchedule, Simulation

    orientation = bool(scene.render is not None and scene.render.orientation_marker)
    if resume is not None:
        state = state_from_checkpoint(resume, scene)
    elif state is None:
        with wall_times.phase("melt") if wall_times is not None else contextlib.nullcontext():
            state = make_initial_state(scene, orientation=orientation)
    engine = make_engine(scene.engine.kind, state, scene)
    observers = []
    again = resume is not None
    if out_dir is not None:
        from .observers.energy_log import EnergyLog

        extra = {"taichi_arch": running_arch() or scene.engine.arch, "arch_asked": scene.engine.arch, "python": platform.python_version(),
                 "machine": platform.machine(), "processor": platform.processor() or "unknown",
                 "melt_collisions_per_particle": melt_collisions(scene)}
        observers.append(EnergyLog(out_dir / "log.h5", scene, log_trigger(scene), extra_parameters=extra,
                                   resume=again, write_interval=LOG_WRITE_INTERVAL))
        if scene.snapshots is not None:
            observers.extend(snapshot_observers(scene, out_dir, resume=again))
        if scene.analysis is not None:
            from .observers.analysis import Analysis

            observers.append(Analysis(out_dir / "analysis.h5", scene, analysis_trigger(scene), resume=again))
        if scene.render is not None:
            from .render.observer import make_render_observers

            observers.extend(make_render_observers(scene, out_dir))
    if progress:
        observers.append(Progress(scene, log_trigger(scene)))
    sim = Simulation(scene=scene, state=state, engine=engine, observers=observers, wall_times=wall_times)
    if scene.forcing is not None:
        from .forcing import WhiteNoise

        sim.forcing = WhiteNoise.from_scene(scene)
    if out_dir is not None:
        ck = scene.checkpoint
        every = ck.every_collisions_per_particle
        sim.checkpoints = CheckpointSchedule(Path(out_dir), ck.every_seconds,
                                             EveryCollisions(every) if every is not None else None)
    if resume is not None:
        sim.restore(resume)
    return sim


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
    injected = sim.forcing.energy_injected if sim.forcing is not None else 0.0
    ratio_theory = sim.ratio_theory
    outside = theory.not_covered(c, s.packing_fraction)
    if outside is not None:  # no number that reads as a prediction
        ratio_theory = math.nan
        T_s = R_s = math.nan
    return {
        "scene": scene.name,
        "engine": sim.engine.name,
        "arch": running_arch() or scene.engine.arch,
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
        "theory_at_same_collisions": ({"temperature_translational": float(T_s), "temperature_rotational": float(R_s)}
                                      if outside is None else None),
        "theory_not_covering": outside,
        "energy_lost": obs["energy_lost"],
        "energy_balance_relative_error": (e_now + obs["energy_lost"] - injected - e0) / e0,
        "total_momentum": [float(x) for x in obs["total_momentum"]],
        "counters": sim.engine.counters(),
        "version": __version__,
        # this process's wall time, split (walltime.py); wall_seconds above is the engine's alone
        "wall": ({k: round(v, 6) for k, v in sim.wall_times.split().items()} if sim.wall_times is not None
                 else None),
    }


def print_summary(summary: dict, stream=sys.stdout) -> None:
    ratio_theory = summary["ratio_theory"]
    theory_text = f"theory {ratio_theory:.4g}" if ratio_theory is not None else "theory inf (spins never change)"
    if summary.get("theory_not_covering"):
        theory_text = f"no theory for {summary['theory_not_covering']}"
    lines = [
        f"scene {summary['scene']}: engine {summary['engine']}, N = {summary['n']}, stopped at {summary['stop_reason']}",
        f"  t = {summary['time']:.6g}, collisions = {summary['collisions']} "
        f"({summary['collisions_per_particle']:.4g} per particle)",
        f"  engine {summary['wall_seconds']:.3g} s, {summary['collisions_per_second']:.3g} collisions/s",
        *([_wall_line(summary["wall"])] if summary.get("wall") else []),
        f"  T = {summary['temperature_translational']:.6g}, R = {summary['temperature_rotational']:.6g}, "
        f"R/T = {summary['ratio']:.4g} ({theory_text})",
        f"  energy balance (E + lost - E0)/E0 = {summary['energy_balance_relative_error']:.2e}",
    ]
    print("\n".join(lines), file=stream)


def _wall_line(wall: dict) -> str:
    """'wall 42.1 s: start 2.3, compile 20.1, melt 0.8, ...' (the phases that took 0.05 s or more)."""
    parts = [f"{name} {wall[name]:.3g}" for name in wall if name != "total" and wall[name] >= 0.05]
    return f"  wall {wall['total']:.3g} s" + (f": {', '.join(parts)} s" if parts else "")


class RunFailed(RuntimeError):
    """A run that could not go on (a write fault); the message is one line for the user."""


def _finish(sim, out_dir: Path | None, quiet: bool) -> dict:
    """summary.json and energy.png (written whole or not at all), and the summary printed."""
    if out_dir is not None:
        from .observers.energy_log import read_energy_log
        from .plots import energy_figure

        with sim._phase("writing"):
            energy_figure(sim.scene, read_energy_log(out_dir / "log.h5"), out_dir / "energy.png")
    summary = summary_of(sim)
    if out_dir is not None:
        # last: a run is complete exactly when its summary is there (granular sweep --resume)
        write_text_safely(out_dir / "summary.json", json.dumps(summary, indent=2) + "\n")
    if not quiet:
        print_summary(summary)
    return summary


def run_simulation(sim, out_dir: Path | None, quiet: bool = False) -> dict:
    """Run a simulation (from :func:`start_run` or :func:`build_simulation`) to its stop and
    finish: summary.json and energy.png into ``out_dir``, the summary printed unless ``quiet``;
    returns the summary. A write fault becomes RunFailed with a line saying what is kept."""
    try:
        sim.run()
        return _finish(sim, out_dir, quiet)
    except Exception as err:
        fault = write_fault(err)
        if fault is None or out_dir is None:
            raise
        kept = latest_checkpoint_note(out_dir)
        raise RunFailed(f"{fault} while writing into {out_dir}; the log up to the failure and {kept} "
                        f"are intact; make room and go on with `granular resume {out_dir}`") from err
    finally:
        if sim.reserve is not None:
            sim.reserve.release()


def latest_checkpoint_note(out_dir: Path) -> str:
    """'the checkpoint at t = ..., s = ...' of the newest good checkpoint, or 'no checkpoint'."""
    try:
        ck = load_latest(out_dir, __version__)
    except CheckpointError:
        ck = None
    if ck is None:
        return "no checkpoint (there was none yet)"
    h = ck.header
    return f"the checkpoint at t = {h['time']:.6g} ({h['collisions_per_particle']:.4g} collisions per particle)"


def _open_folder(out_dir: Path) -> SpaceReserve:
    """Make the output folder and hold its space reserve; a folder that cannot be written is a
    RunFailed before anything else is written."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        return SpaceReserve(out_dir)
    except OSError as err:
        raise RunFailed(f"cannot write into {out_dir}: {FAULT_ERRNOS.get(err.errno, err.strerror)}") from err


def refuse_serial_on_device(scene: Scene) -> None:
    """edmd is serial (one event at a time): on a device it would run on one thread, so it is
    refused there (docs/performance.md, "Backends"). Call after :func:`init_taichi`.

    Raises:
        SceneError: engine.kind = 'edmd' while Taichi runs on a device.
    """
    arch = running_arch() or "cpu"
    if scene.engine.kind == "edmd" and arch != "cpu":
        raise SceneError(f"engine.kind = 'edmd' is serial and runs on the CPU only, not on {arch}: "
                         f"use --engine stepped (parallel, the same collisions with rule = 'exact') or --arch cpu")


def start_run(scene: Scene, out_dir: Path | None, progress: bool = False, overwrite: bool = False,
              stop: "StopRequest | None" = None):
    """The checks, the output folder and the simulation of a run of a checked scene, ready for
    :func:`run_simulation`. A folder that holds a run's outputs is refused
    (:class:`OutputsExist`) unless ``overwrite``, which removes them first. ``stop``, set by a
    signal handler, ends the run at its next stop with a checkpoint (simulation.Interrupted)."""
    from .walltime import WallTimes

    wall_times = WallTimes()
    if out_dir is not None:
        out_dir = Path(out_dir)
        if overwrite:
            clear_outputs(out_dir)
        else:
            refuse_existing(out_dir)
    with wall_times.phase("start"):
        init_taichi(scene.engine.arch)
        refuse_serial_on_device(scene)
        reserve = _open_folder(out_dir) if out_dir is not None else None
    try:
        with wall_times.phase("start"):
            sim = build_simulation(scene, out_dir, progress=progress, wall_times=wall_times)
    except Exception as err:
        if reserve is not None:
            reserve.release()
        if out_dir is not None and write_fault(err):
            raise RunFailed(f"cannot write into {out_dir}: {write_fault(err)}") from err
        raise
    sim.reserve = reserve
    if stop is not None:
        sim.stop_request = stop
    return sim


def run_scene(scene: Scene, out_dir: Path | None, progress: bool = False, quiet: bool = False,
              overwrite: bool = False, stop: "StopRequest | None" = None) -> dict:
    """Run a checked scene; write log.h5, energy.png, summary.json and checkpoints into
    ``out_dir`` (see :func:`start_run`)."""
    out_dir = None if out_dir is None else Path(out_dir)
    return run_simulation(start_run(scene, out_dir, progress=progress, overwrite=overwrite, stop=stop),
                          out_dir, quiet)


RESUMABLE_SECTION = "run"
# keys outside [run] that a resume may change: where the kernels run (a checkpoint holds plain
# f64/i64 arrays, portable across backends; docs/performance.md, "Backends")
RESUMABLE_KEYS = ("engine.arch",)


def _same_scene(a: Scene, b: Scene) -> bool:
    """The same run: every resolved value but the stop ([run]) and the checkpoint cadence."""
    skip = (RESUMABLE_SECTION, "checkpoint", "name", "description")
    ra, rb = a.resolved(), b.resolved()
    if isinstance(ra.get("engine"), dict) and isinstance(rb.get("engine"), dict):
        ra, rb = dict(ra), dict(rb)
        ra["engine"] = {k: v for k, v in ra["engine"].items() if f"engine.{k}" not in RESUMABLE_KEYS}
        rb["engine"] = {k: v for k, v in rb["engine"].items() if f"engine.{k}" not in RESUMABLE_KEYS}
    return all(ra[k] == rb[k] for k in ra if k not in skip)


def start_resume(out_dir: Path, run_overrides: Sequence[str] = (), progress: bool = False, warn=None,
                 stop: "StopRequest | None" = None):
    """The simulation that goes on with the run in ``out_dir`` from its last good checkpoint, to
    its scene's stop or to a later one given as ``run.KEY=VALUE`` overrides, ready for
    :func:`run_simulation`; None when the run is already complete at that stop (nothing is
    written then). A run killed before its first checkpoint starts again from its beginning.
    ``warn`` takes the one-line notes (a checkpoint refused, the fallback used).

    Refused (SceneError): an override outside [run]. Refused (CheckpointError): a folder without
    a usable checkpoint, a checkpoint of another program version, or one whose scene is not the
    one in the folder's log."""
    out_dir = Path(out_dir)
    for item in run_overrides:
        key = item.split("=", 1)[0].strip()
        section = key.split(".", 1)[0]
        if section != RESUMABLE_SECTION and key not in RESUMABLE_KEYS:
            raise SceneError(f"--set {item!r}: granular resume changes only the stop ({RESUMABLE_SECTION}.KEY=VALUE) "
                             f"and {', '.join(RESUMABLE_KEYS)}")
    ck = load_latest(out_dir, __version__, warn=warn)
    log = out_dir / "log.h5"
    if ck is None:
        if not log.exists():
            raise CheckpointError(f"{out_dir} holds no checkpoint to go on from, and no run's log")
        # killed before its first checkpoint: the start is made again from the scene, bit for bit
        from .observers.energy_log import read_parameters

        try:
            toml, overrides, name = read_parameters(log)
        except (OSError, KeyError) as err:
            raise CheckpointError(f"{out_dir} holds no checkpoint, and its log cannot be read to start "
                                  f"again ({err}); start afresh with granular run --overwrite") from None
        scene = load_scene_text(toml, name, [*overrides, *run_overrides])
        if warn is not None:
            warn(f"{out_dir} holds no checkpoint yet: the run starts again from its beginning")
        return start_run(scene, out_dir, progress=progress, overwrite=True, stop=stop)
    h = ck.header
    scene = load_scene_text(h["scene_toml"], h["scene_name"], [*h["overrides"], *run_overrides])
    if log.exists():
        from .observers.energy_log import read_parameters

        toml, overrides, name = read_parameters(log)
        if not _same_scene(scene, load_scene_text(toml, name, overrides)):
            raise CheckpointError(f"{ck.path}: its scene is not the one of {log}; it belongs to another run")
    from .walltime import WallTimes

    wall_times = WallTimes()
    with wall_times.phase("start"):
        init_taichi(scene.engine.arch)
        refuse_serial_on_device(scene)
        sim = build_simulation(scene, out_dir, progress=progress, resume=ck, wall_times=wall_times)
    if sim.stop_reached():
        sim.close(failed=False)
        if not (out_dir / "summary.json").exists():  # killed after its last checkpoint, before its summary
            _finish(sim, out_dir, quiet=True)
            if warn is not None:
                warn(f"{out_dir}: the run had reached its stop; its summary and plot were missing and are "
                     f"written now from its last checkpoint")
        return None
    sim.reserve = _open_folder(out_dir)
    if stop is not None:
        sim.stop_request = stop
    return sim


def resume_run(out_dir: Path, run_overrides: Sequence[str] = (), progress: bool = False,
               quiet: bool = False, warn=None, stop: "StopRequest | None" = None) -> dict | None:
    """Go on with the run in ``out_dir`` (see :func:`start_resume`); returns the summary, or None
    when the run is already complete at its stop."""
    sim = start_resume(out_dir, run_overrides, progress=progress, warn=warn, stop=stop)
    return None if sim is None else run_simulation(sim, Path(out_dir), quiet)

"""``granular render SNAPSHOT_FILE``: stills or a movie from the snapshots of an H5MD file,
with other camera or colour settings than the run had.

The scene comes from ``/parameters`` (attribute ``scene_toml``); its ``[render]`` table (or the
defaults) is overridden by ``--set render.key=value`` and the size options. Values in the file
are physical; T and R of each frame are computed from its velocities and spins, collisions per
particle are read from ``/observables/`` of the file, or else of the run's ``log.h5`` beside it.
"""

from __future__ import annotations

import argparse
import sys
import tomllib
from pathlib import Path

import numpy as np

from ..scene import SceneError, load_scene_text, parse_section
from .settings import RenderSettings


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("snapshot_file", type=Path, help="H5MD file with /particles/all snapshots")
    parser.add_argument("--out", type=Path, default=None,
                        help="output folder (default: <file without suffix>_render/ beside it)")
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                        help="override a scene value, e.g. render.colouring=spin_view (repeatable)")
    parser.add_argument("--stills", action="store_true", help="a PNG of every chosen snapshot")
    parser.add_argument("--movie", action="store_true", help="an mp4 of the chosen snapshots (default)")
    parser.add_argument("--frames", default=None, metavar="START:STOP:STEP",
                        help="which snapshots, as a Python slice (default: all)")
    parser.add_argument("--width", type=int, default=None, help="frame width in pixels")
    parser.add_argument("--height", type=int, default=None, help="frame height in pixels")
    parser.add_argument("--fps", type=int, default=None, help="movie frames per second")


def _text(value) -> str:
    return value.decode() if isinstance(value, bytes) else str(value)


def settings_from(scene_toml: str, overrides: list[str], width: int | None = None,
                  height: int | None = None, fps: int | None = None) -> RenderSettings:
    """The scene's [render] table (or defaults) with ``render.*`` overrides applied and checked."""
    table = dict(tomllib.loads(scene_toml).get("render", {}))
    for item in overrides:
        lhs, _, raw = item.partition("=")
        section, _, key = lhs.strip().partition(".")
        if section != "render":
            continue
        try:
            table[key.strip()] = tomllib.loads(f"v = {raw.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            table[key.strip()] = raw.strip()
    for key, value in (("width", width), ("height", height), ("fps", fps)):
        if value is not None:
            table[key] = value
    return parse_section(RenderSettings, table, "render")


def _ensure_taichi() -> None:
    import taichi as ti

    if ti.lang.impl.get_runtime().prog is None:
        ti.init(arch=ti.cpu, default_fp=ti.f64, offline_cache=True)


def _observable(f, name: str):
    group = f.get(f"observables/{name}")
    if group is None or "time" not in group or "value" not in group:
        return None
    return np.asarray(group["time"][()], dtype=float), np.asarray(group["value"][()], dtype=float)


def run(args) -> int:
    import h5py
    from PIL import Image

    from .. import theory
    from ..state import State
    from .caption import FrameInfo, compose, rgb
    from .movie import MovieWriter
    from .observer import scene_title
    from .renderer import Renderer

    path: Path = args.snapshot_file
    if not path.is_file():
        print(f"granular render: no file {path}", file=sys.stderr)
        return 2
    out = args.out or path.with_name(path.stem + "_render")
    with h5py.File(path, "r") as f:
        if "particles/all/position" not in f:
            print(f"granular render: {path} has no /particles/all/position snapshots", file=sys.stderr)
            return 2
        scene_toml = _text(f["parameters"].attrs.get("scene_toml", "")) if "parameters" in f else ""
        try:
            other = [o for o in args.set if not o.strip().startswith("render.")]
            name = _text(f["parameters"].attrs.get("scene_name", path.stem)) if "parameters" in f else path.stem
            scene = load_scene_text(scene_toml, name, other) if scene_toml else None
            settings = settings_from(scene_toml, args.set, args.width, args.height, args.fps)
        except SceneError as err:
            print(f"granular render: {err}", file=sys.stderr)
            return 2
        pos = f["particles/all/position"]
        times = np.asarray(pos["time"][()], dtype=float)
        steps = np.asarray(pos["step"][()], dtype=float)  # cumulative collisions
        count = len(times)
        chosen = range(count)
        if args.frames:
            parts = [int(p) if p else None for p in args.frames.split(":")]
            chosen = range(count)[slice(*parts)]
        if len(chosen) == 0:
            print("granular render: no snapshots chosen", file=sys.stderr)
            return 2
        want_movie = args.movie or not args.stills
        if want_movie and (settings.width % 2 or settings.height % 2):
            print("granular render: the movie needs even --width and --height", file=sys.stderr)
            return 2
        vel = f.get("particles/all/velocity")
        spin = f.get("particles/all/angular_velocity")
        quat = f.get("particles/all/orientation")
        edges = f["particles/all/box/edges/value"][()] if "particles/all/box/edges/value" in f else None
        cpp = _observable(f, "collisions_per_particle")
        obs_T = _observable(f, "temperature_translational")
        obs_R = _observable(f, "temperature_rotational")
        sibling_log = path.with_name("log.h5")
        if obs_T is None and sibling_log.is_file():  # the run's energy log, beside its snapshots
            from ..observers.energy_log import read_energy_log

            log = read_energy_log(sibling_log)
            cpp = log["time"], log["collisions_per_particle"]
            obs_T = log["time"], log["temperature_translational"]
            obs_R = log["time"], log["temperature_rotational"]

        k = scene.system.inertia_factor if scene else 0.4
        ratio = (theory.asymptotic_ratio(scene.collision.normal_restitution,
                                         scene.collision.tangential_restitution, k) if scene else float("nan"))
        _ensure_taichi()
        out.mkdir(parents=True, exist_ok=True)
        state = renderer = movie = None
        history: list[tuple[float, float, float]] = []
        last = None
        try:
            for index in chosen:
                r = np.asarray(pos["value"][index], dtype=float)
                v = np.asarray(vel["value"][index], dtype=float) if vel is not None else np.zeros_like(r)
                w = np.asarray(spin["value"][index], dtype=float) if spin is not None else np.zeros_like(r)
                L = float(np.ravel(edges[min(index, len(edges) - 1)] if np.ndim(edges) > 1 else edges)[0]) \
                    if edges is not None else scene.system.box_length
                if state is None:
                    state = State.from_numpy(r, v, w, L, k, orientation=quat is not None)
                    renderer = Renderer(settings, len(r), L)
                else:
                    state.position.from_numpy(r)
                    state.velocity.from_numpy(v)
                    state.spin.from_numpy(w)
                if quat is not None:
                    state.orientation.from_numpy(np.asarray(quat["value"][index], dtype=float))
                t = float(times[index])
                T = float(np.mean(np.sum(v * v, axis=1)) / 3)
                R = float(k / 4 * np.mean(np.sum(w * w, axis=1)) / 3)
                if obs_T is not None and obs_R is not None:
                    keep = obs_T[0] <= t * (1 + 1e-12)
                    history = list(zip(obs_T[0][keep], obs_T[1][keep], np.interp(obs_T[0][keep], *obs_R)))
                else:
                    history.append((t, T, R))
                s = float(np.interp(t, *cpp)) if cpp is not None else 2.0 * steps[index] / len(r)
                thermal = None
                if scene is not None and (scene.log.thermal or scene.analysis is not None):
                    from ..analysis.fields import grid_cells, thermal_scalars

                    thermal = thermal_scalars(np.mod(r, L), v, w, L, k,
                                              grid_cells(len(r), L))["temperature_ratio_thermal"]
                info = FrameInfo(t, s, T, R, ratio, title=scene_title(scene) if scene else path.stem,
                                 history=history, ratio_thermal=thermal)
                frame = compose(renderer.render(state, index), settings, info)
                last = frame
                if args.stills:
                    Image.fromarray(rgb(frame)).save(out / f"snapshot_{index:05d}.png")
                if want_movie:
                    if movie is None:
                        movie = MovieWriter(out / "movie.mp4", settings.width, settings.height, fps=settings.fps,
                                            crf=settings.crf, keyframe_every=settings.keyframe_every)
                    movie.write(frame)
        finally:
            if movie is not None:
                movie.close()
        if last is not None and not args.stills:
            Image.fromarray(rgb(last)).save(out / "last.png")
    print(f"granular render: {len(chosen)} snapshot(s) -> {out}")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="granular render", description=__doc__.splitlines()[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())

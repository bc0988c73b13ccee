"""The ``granular`` command: ``run`` a scene, ``render`` snapshots again, ``stress`` the engine,
``validate`` the physics, ``bench`` its speed.

Exit status: 0 on success, 2 on a bad scene or bad arguments (message on stderr, nothing
written), 1 on a failure during the run.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import __version__


def _add_run(sub) -> None:
    p = sub.add_parser("run", help="run a scene (default: the paper's Fig. 1 in a small box)",
                       description="Run a scene and write log.h5, energy.png and summary.json.")
    p.add_argument("scene", nargs="?", default=None,
                   help="a scene file, or the name of a shipped scene (default: 'default')")
    p.add_argument("--engine", choices=("edmd", "stepped"), help="override [engine] kind")
    p.add_argument("--arch", choices=("cpu", "gpu"), help="override [engine] arch")
    p.add_argument("--out", type=Path, help="output folder (default: renders/<scene>/)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override one scene value (repeatable)")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary on the terminal")


def _run(args) -> int:
    from .engines.base import CollapseError
    from .run import RENDERS, NoDevice, run_scene
    from .scene import SceneError, load_scene

    overrides = list(args.overrides)
    if args.engine:
        overrides.append(f"engine.kind={args.engine}")
    if args.arch:
        overrides.append(f"engine.arch={args.arch}")
    try:
        scene = load_scene(args.scene, overrides)
    except SceneError as err:
        print(f"granular: error: {err}", file=sys.stderr)
        return 2
    out = args.out if args.out is not None else RENDERS / scene.name
    try:
        run_scene(scene, out, progress=not args.quiet, quiet=args.quiet)
    except NoDevice as err:
        print(f"granular: error: {err}", file=sys.stderr)
        return 2
    except CollapseError as err:
        print(f"granular: run stopped: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("granular: interrupted; the log keeps what was written", file=sys.stderr)
        return 1
    return 0


def _add_stress(sub) -> None:
    p = sub.add_parser("stress", help="numerical stability in the hardest corners (pass/fail per case)",
                       description="Run the stress cases with the exact engine and write stress.md and "
                                   "stress.json.")
    p.add_argument("--quick", action="store_true", help="smaller cases (a minute or two)")
    p.add_argument("--out", type=Path, default=Path("renders") / "stress", help="report folder")
    p.add_argument("--case", dest="cases", action="append", metavar="NAME", help="run only this case (repeatable)")
    p.add_argument("--n", type=int, help="spheres per case (default 300 quick, 1000 full)")


def _stress(args) -> int:
    from .stress import cases, run_stress

    known = [c.name for c in cases(args.quick)]
    unknown = [c for c in (args.cases or []) if c not in known]
    if unknown:
        print(f"granular: error: unknown stress case {unknown[0]!r}; cases: {', '.join(known)}", file=sys.stderr)
        return 2
    outcomes = run_stress(args.out, quick=args.quick, names=args.cases, n=args.n)
    return 0 if all(o.passed for o in outcomes) else 1


def _at_least_one(option: str, value: int | None) -> bool:
    """An optional count given on the command line is absent or >= 1 (else say so on stderr)."""
    if value is not None and value < 1:
        print(f"granular: error: {option} must be at least 1, got {value}", file=sys.stderr)
        return False
    return True


def _add_validate(sub) -> None:
    from .validation.report import SECTION_NAMES

    p = sub.add_parser("validate", help="the kinetic theory against the exact dynamics (report with plots)",
                       description="Reproduce the paper's figures and check the theory (initial rates, R/T on a "
                                   "grid, Enskog rate, t^-2 law, both engines); writes validation.md and PNGs.")
    p.add_argument("--quick", action="store_true", help="a reduced version (a few minutes)")
    p.add_argument("--out", type=Path, default=Path("renders") / "validation", help="report folder")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: one per core)")
    p.add_argument("--section", dest="sections", action="append", choices=SECTION_NAMES,
                   help="run only this section (repeatable)")
    p.add_argument("--resume", action="store_true", help="reuse the runs already in OUT/runs.jsonl")


def _validate(args) -> int:
    from .validation.report import run_validation

    if not _at_least_one("--workers", args.workers):
        return 2
    return run_validation(args.out, quick=args.quick, workers=args.workers, sections=args.sections,
                          resume=args.resume)


def _add_bench(sub) -> None:
    p = sub.add_parser("bench", help="kernel throughput against N and phi, and the cost of each optional feature",
                       description="Time both engines on this machine and write bench.json, bench.md and "
                                   "throughput.png.")
    p.add_argument("--quick", action="store_true", help="a reduced grid (a few minutes)")
    p.add_argument("--out", type=Path, default=Path("renders") / "bench", help="report folder")
    p.add_argument("--only", dest="sections", nargs="+", metavar="SECTION",
                   help="run only these sections: throughput, features, tradeoff (run time against error, "
                        "written to OUT/tradeoff/)")
    p.add_argument("--workers", type=int, default=None,
                   help="worker processes for the tradeoff study (default: one per core)")
    p.add_argument("--repeats", type=int, help="timed repeats per measurement (default 5 edmd / 3 stepped, "
                                               "quick 3 / 2)")


def _bench(args) -> int:
    from .bench import SECTIONS

    known = SECTIONS + ("tradeoff",)
    unknown = [s for s in (args.sections or []) if s not in known]
    if unknown:
        print(f"granular: error: unknown bench section {unknown[0]!r}; sections: {', '.join(known)}",
              file=sys.stderr)
        return 2
    if not (_at_least_one("--workers", args.workers) and _at_least_one("--repeats", args.repeats)):
        return 2
    if args.out.exists() and not args.out.is_dir():
        print(f"granular: error: --out {args.out} exists and is not a folder", file=sys.stderr)
        return 2
    chosen = args.sections or list(known)
    try:
        timed = [s for s in chosen if s in SECTIONS]
        if timed:
            from .bench import run_bench

            run_bench(args.out, quick=args.quick, sections=timed, repeats=args.repeats)
        if "tradeoff" in chosen:
            from .tradeoff import run_tradeoff

            run_tradeoff(args.out / "tradeoff", quick=args.quick, workers=args.workers)
    except KeyboardInterrupt:
        print(f"granular: interrupted; {args.out}/bench.json keeps what was measured", file=sys.stderr)
        return 1
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="granular", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"granular {__version__}")
    sub = parser.add_subparsers(dest="command")
    _add_run(sub)
    _add_stress(sub)
    _add_validate(sub)
    _add_bench(sub)
    from .render import rerender

    rerender.add_arguments(sub.add_parser("render", help="re-render stills or a movie from an H5MD snapshot file"))
    args = parser.parse_args(argv)
    if args.command == "run":
        return _run(args)
    if args.command == "render":
        return rerender.run(args)
    if args.command == "stress":
        return _stress(args)
    if args.command == "validate":
        return _validate(args)
    if args.command == "bench":
        return _bench(args)
    parser.print_help()
    return 2


if __name__ == "__main__":
    sys.exit(main())

"""Collisions per second of the stepped engine (exact and mutual, a few step fractions)
against edmd, side by side in one run on this machine: an elastic smooth gas after melting.

    python bench/stepped_bench.py --n 32000 --phi 0.1 0.3 --cpp 2
    python bench/stepped_bench.py --n 256000 --phi 0.1 --cpp 1 --rules exact --list-steps 1 1.5 2
"""

import argparse
import itertools
import json
import time


from granular.collision import RuleFlags
from granular.machine import describe
from granular.run import init_taichi
from granular.scene import load_scene_text
from granular.state import State

SCENE = """
[system]
n = {n}
packing_fraction = {phi}
[collision]
normal_restitution = 1.0
tangential_restitution = -1.0
[initial]
temperature_translational = 1.0
temperature_rotational = 0.0
[run]
until_collisions_per_particle = 1
"""


def warm_serial_repair(eng):
    """Load the serial repair's kernel before the timing (else the first repair inside the
    timed run pays for it): one step of the engine replayed serially, then thrown away."""
    eng._copy(forward=True)
    eng._serial(eng._now + eng._dt)
    eng._copy(forward=False)
    eng.stats["serial_collisions"] = 0


def measure(make, n, cpp):
    """Build the engine (compiles), warm up 0.2 collisions per particle, then time ``cpp``."""
    eng = make()
    if hasattr(eng, "_serial"):
        warm_serial_repair(eng)
    eng.advance(until_collisions=eng.collisions + max(1, int(0.2 * n / 2)))
    c0, t0 = eng.collisions, time.perf_counter()
    eng.advance(until_collisions=c0 + int(cpp * n / 2))
    wall = time.perf_counter() - t0
    return (eng.collisions - c0) / wall, wall, eng.counters()


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, nargs="+", default=[32000])
    ap.add_argument("--phi", type=float, nargs="+", default=[0.1, 0.3])
    ap.add_argument("--cpp", type=float, default=2.0, help="collisions per particle timed")
    ap.add_argument("--fractions", type=float, nargs="+", default=[0.25, 1.0])
    ap.add_argument("--skin", type=float, default=None)
    ap.add_argument("--list-steps", type=float, nargs="+", default=[None],
                    help="steps the automatic skin lets a list last (the engine's default if not given)")
    ap.add_argument("--rules", nargs="+", default=["exact", "mutual"])
    ap.add_argument("--arch", default="cpu")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    init_taichi(args.arch)
    from granular.engines.edmd import EventDrivenEngine
    from granular.engines.stepped import SteppedEngine
    from granular.initial import make_initial_state

    rule = RuleFlags(rough=False, friction=False, tc=False)
    common = dict(rule=rule, normal_restitution=1.0, tangential_restitution=-1.0, friction=None, tc=None)
    rows = []
    print(f"machine: {describe()}, arch {args.arch}")
    for n in args.n:
        for phi in args.phi:
            scene = load_scene_text(SCENE.format(n=n, phi=phi), "bench")
            s0 = make_initial_state(scene)
            arrays = [a.to_numpy() for a in (s0.position, s0.velocity, s0.spin)]
            fresh = lambda: State.from_numpy(*arrays, s0.box_length, s0.inertia_factor)
            base, _, _ = measure(lambda: EventDrivenEngine(state=fresh(), **common), n, args.cpp)
            print(f"N={n} phi={phi}: edmd {base / 1e6:.3f} M coll/s")
            rows.append(dict(n=n, phi=phi, engine="edmd", rate=base))
            for resolution, fraction, list_steps in itertools.product(args.rules, args.fractions,
                                                                       args.list_steps):
                options = {} if list_steps is None else dict(list_steps=list_steps)
                rate, wall, c = measure(lambda: SteppedEngine(
                    state=fresh(), resolution=resolution, step_fraction=fraction, skin=args.skin,
                    **options, **common), n, args.cpp)
                coll = c["collisions"]
                ls = "" if list_steps is None else f" list_steps {list_steps:g}"
                print(f"  stepped {resolution:6s} step {fraction:4g} mft{ls}: {rate / 1e6:.3f} M coll/s "
                      f"(x{rate / base:.2f} edmd); per step: {c['rounds'] / max(c['steps'], 1):.1f} rounds, "
                      f"{c['collisions_per_round']:.0f} coll/round; rebuilds/step "
                      f"{c['list_rebuilds'] / max(c['steps'], 1):.2f}, skin {c['skin']:.2f}, "
                      f"cap {c['neighbour_capacity']}; violations {c['violations']} "
                      f"({c['violations'] / max(coll, 1):.2e}/coll), repairs {c['repairs']}")
                rows.append(dict(n=n, phi=phi, engine="stepped", rule=resolution, step_fraction=fraction,
                                 list_steps=list_steps,
                                 rate=rate, ratio=rate / base, counters=c))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1, default=float)


if __name__ == "__main__":
    main()

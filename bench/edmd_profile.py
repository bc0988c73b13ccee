"""What limits edmd: the parts of an event timed alone on the engine's own arrays.

    python bench/edmd_profile.py [--n 32000 1000000] [--phi 0.1] [--collisions 2] [--samples 1000000]

For each N: an elastic rough gas (as `granular bench`), made and run for a while by edmd in
three memory orders, each timed over the same collisions, interleaved: the slots renumbered in
cell order (the default), the same without huge pages, and the spheres in a random order never
renumbered. Per collision it reports the events, cell crossings and stale events; and, timed
alone on the engine's arrays with the same random spheres: one tree update (a random leaf, and
the leaf of the previous update's neighbour slot, as after a collision in cell order), one
full prediction (27 cells) and one crossing prediction (the 9 new cells). The model

    per collision = (2 + crossings + stale) tree updates + (2 + stale) full + crossings partial

against the measured time per collision says what share each part has; the rest is the
collision itself, the cell moves and the loop. Rates are best-of-three per part (the machine
may be shared). Under `valgrind --tool=cachegrind`, `--events K` processes K events after the
set-up and exits, so the difference of two such runs gives cache misses per event
(docs/performance.md).
"""


import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import taichi as ti  # noqa: E402

from granular.engines import edmd as E  # noqa: E402
from granular.engines import tournament  # noqa: E402


@ti.kernel
def tree_updates(ids: E.i32a, tree_time: E.f64a, tree_id: E.i32a, offsets: E.i32a, levels: ti.i32) -> ti.f64:
    """Replay the tree's groups from each leaf in ``ids`` (given a time just above its own, so
    that the groups it wins are replayed), then put the leaf's time back."""
    ti.loop_config(serialize=True)
    for q in range(ids.shape[0]):
        i = ids[q]
        t = tree_time[i]
        tournament.wide_update(i, t * (1.0 + 1e-15) + 1e-300, tree_time, tree_id, offsets, levels)
        tournament.wide_update(i, t, tree_time, tree_id, offsets, levels)
    return tree_time[offsets[levels - 1]]


@ti.kernel
def predictions(ids: E.i32a, kin: E.vec8a, ev: E.vec8a, head: E.i32a, box: E.f64a,
                full: ti.template()) -> ti.f64:
    """Predict each sphere in ``ids`` at its own clock, storing nothing."""
    L = box[E.B_L]
    size = box[E.B_CELL]
    ncell = ti.cast(ti.round(L / size), ti.i32)
    acc = 0.0
    ti.loop_config(serialize=True)
    for q in range(ids.shape[0]):
        i = ids[q]
        k = kin[i]
        e = E.predict(i, k, ev[i], k[E.K_CLOCK], full, kin, head, ncell, size, L)
        acc += ti.min(e[E.E_COLLISION], e[E.E_CROSSING])
    return acc


def best(f, repeats: int = 3) -> float:
    out = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        f()
        out = min(out, time.perf_counter() - start)
    return out


def parts(eng, samples: int, rng) -> dict:
    """Nanoseconds per tree update and per prediction, on the engine's arrays."""
    n = eng.state.n
    ids = rng.integers(0, n, samples).astype(np.int32)
    random_ids = ti.ndarray(ti.i32, shape=samples)
    random_ids.from_numpy(ids)
    pairs = ids.copy()
    pairs[1::2] = np.minimum(pairs[0::2] + 1, n - 1)  # a neighbour slot after each random one
    neighbour_ids = ti.ndarray(ti.i32, shape=samples)
    neighbour_ids.from_numpy(pairs)
    args = (eng.kin, eng.ev, eng.head, eng.box)
    for full in (True, False):
        predictions(random_ids, *args, full)
    tree = (eng.tree_time, eng.tree_id, eng.tree_offsets, eng.tree_levels)
    tree_updates(random_ids, *tree)
    ns = lambda seconds: 1e9 * seconds / samples
    return {
        "tree_update_random": ns(best(lambda: tree_updates(random_ids, *tree)) / 2),
        "tree_update_after_neighbour": ns(best(lambda: tree_updates(neighbour_ids, *tree)) / 2),
        "predict_full": ns(best(lambda: predictions(random_ids, *args, True))),
        "predict_crossing": ns(best(lambda: predictions(random_ids, *args, False))),
    }


def profile(n: int, phi: float, per_particle: float, samples: int) -> dict:
    from granular.bench import equilibrate, fresh_state, gas
    from granular.engines import make_engine
    from granular.initial import make_initial_state
    from granular.state import State

    scene = gas(n, phi, 1.0, 1.0)
    template = make_initial_state(scene)
    equilibrate(scene, template)
    rng = np.random.default_rng(1)
    shuffled = rng.permutation(n)
    real = E.advise_huge_pages
    orders = {}
    for name, kwargs, huge, state in (
            ("cell order", {}, True, fresh_state(template)),
            ("cell order, 4 KiB pages", {}, False, fresh_state(template)),
            ("random order", {"sort_every": None}, True,
             State.from_numpy(template.wrapped_position()[shuffled], template.physical_velocity()[shuffled],
                              template.physical_spin()[shuffled], template.box_length, template.inertia_factor))):
        E.advise_huge_pages = real if huge else (lambda *a: 0)
        try:
            eng = make_engine("edmd", state, scene, **kwargs)
        finally:
            E.advise_huge_pages = real
        eng.advance(until_collisions=n // 10)
        orders[name] = {"engine": eng, "seconds": [], "collisions": []}
    work = round(per_particle * n / 2)
    for _ in range(3):
        for o in orders.values():
            eng = o["engine"]
            c0, w0 = eng.collisions, time.perf_counter()
            eng.advance(until_collisions=c0 + work)
            o["seconds"].append(time.perf_counter() - w0)
            o["collisions"].append(eng.collisions - c0)
    out = {"n": n, "packing_fraction": phi, "orders": {}}
    for name, o in orders.items():
        eng = o["engine"]
        c0 = dict(eng.counters())
        eng.advance(until_collisions=eng.collisions + work)
        c1 = eng.counters()
        per = {k: (c1[k] - c0[k]) / (c1["collisions"] - c0["collisions"])
               for k in ("events", "cell_crossings", "stale_events")}
        ns_per_collision = 1e9 * min(s / c for s, c in zip(o["seconds"], o["collisions"]))
        p = parts(eng, samples, rng)
        updates = 2 + per["cell_crossings"] + per["stale_events"]
        model = {"tree": updates * p["tree_update_random"],
                 "full predictions": (2 + per["stale_events"]) * p["predict_full"],
                 "crossing predictions": per["cell_crossings"] * p["predict_crossing"]}
        out["orders"][name] = {"ns_per_collision": ns_per_collision, "per_collision": per, "parts_ns": p,
                               "model_ns": model, "spheres_per_cell": n / eng.ncell ** 3}
        del o["engine"], eng
    out["load_average"] = list(os.getloadavg())
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, nargs="+", default=[32_000, 1_000_000])
    p.add_argument("--phi", type=float, default=0.1)
    p.add_argument("--collisions", type=float, default=2.0, help="collisions per particle per timed repeat")
    p.add_argument("--samples", type=int, default=1_000_000, help="spheres per timed part")
    p.add_argument("--events", type=int, help="cachegrind mode: process this many events after the set-up, exit")
    p.add_argument("--state", type=Path, help="cachegrind mode: start from this .npz (position, velocity, spin, "
                                              "box_length) instead of making one")
    p.add_argument("--json", type=Path)
    args = p.parse_args()
    from granular.run import init_taichi

    init_taichi("cpu")
    if args.events is not None:
        from granular.bench import equilibrate, gas
        from granular.engines import make_engine
        from granular.initial import make_initial_state

        from granular.state import State

        scene = gas(args.n[0], args.phi, 1.0, 1.0)
        if args.state is not None:
            d = np.load(args.state)
            state = State.from_numpy(d["position"], d["velocity"], d["spin"], float(d["box_length"]),
                                     scene.system.inertia_factor)
        else:
            state = make_initial_state(scene)
            equilibrate(scene, state, most=2.0)
        eng = make_engine("edmd", state, scene)
        eng.advance(until_collisions=eng.collisions + args.n[0] // 10)
        eng._run(t_stop=float("inf"), collision_stop=2 ** 62, max_events=args.events)
        print(json.dumps(eng.counters()))
        return
    from granular.machine import describe

    results = []
    print(f"{describe()}; load {os.getloadavg()[0]:.2f}")
    for n in args.n:
        r = profile(n, args.phi, args.collisions, args.samples)
        results.append(r)
        print(f"N = {n}, phi = {args.phi:g} (load {r['load_average'][0]:.2f}):")
        for name, o in r["orders"].items():
            pc, pt, m = o["per_collision"], o["parts_ns"], o["model_ns"]
            print(f"  {name:24s} {o['ns_per_collision']:6.0f} ns per collision ({1e3 / o['ns_per_collision']:.3f} M/s); "
                  f"per collision {pc['events']:.2f} events, {pc['cell_crossings']:.2f} crossings, "
                  f"{pc['stale_events']:.3f} stale; {o['spheres_per_cell']:.2f} spheres per cell")
            print(f"  {'':24s} tree update {pt['tree_update_random']:.0f} ns (after a neighbour slot "
                  f"{pt['tree_update_after_neighbour']:.0f}), full prediction {pt['predict_full']:.0f} ns, "
                  f"crossing prediction {pt['predict_crossing']:.0f} ns")
            total = sum(m.values())
            print(f"  {'':24s} model: " + ", ".join(f"{k} {v:.0f} ns ({v / o['ns_per_collision']:.0%})"
                                                    for k, v in m.items())
                  + f"; rest {o['ns_per_collision'] - total:.0f} ns")
    if args.json:
        args.json.write_text(json.dumps({"machine": describe(), "results": results}, indent=1))


if __name__ == "__main__":
    main()

"""The GPU check of the stepped engine, for a machine with an NVIDIA GPU.

For each N (default 1e5, 1e6, 1e7) and precision (f64, f32) it runs ``stepped`` (exact rule,
default step) on a rough inelastic gas (e = 0.9, beta = 0, phi = 0.1, one seed) and reports
collisions per second, the host's wall time per step (launches and read-backs included),
launches and rounds per step and rounds per launch (both kernels of a step counted), the
engine's bytes per sphere (state included), and T and R
at a fixed physical time against the CPU run of the same start (f64: the same collisions, so
equal to round-off; f32: to its rounding). ``edmd`` is timed on the device too (serial there).
The lattice start is not melted (melting runs edmd, serial: hopeless on a GPU at N = 1e7), and
velocities and spins come from numpy, so both devices start from the same bits.

    python bench/gpu_check.py --out renders/gpu_check                    # on the GPU machine
    python bench/gpu_check.py --n 3000 10000 --gpu-arch cpu --cpp 0.5    # the same script, CPU twice

Each device runs in its own process (Taichi picks one arch per process). The CPU reference
is run only for N <= --cpu-max-n. Writes OUT/gpu_check.json and OUT/gpu_check.md.
"""

import argparse
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

SCENE = """
[system]
n = {n}
packing_fraction = {phi}
seed = {seed}
[collision]
normal_restitution = 0.9
tangential_restitution = 0.0
[initial]
temperature_translational = 1.0
temperature_rotational = 1.0
melt_collisions_per_particle = 0
[engine]
kind = "stepped"
precision = "{precision}"
[run]
until_collisions_per_particle = 1
"""
# agreement of T and R with the CPU at the check time (about one collision per particle): f64
# follows the same collisions, so only the order of the sums differs; f32 rounds every stored
# vector to 32 bits
AGREEMENT = {"f64": 1e-9, "f32": 1e-4}


def worker(arch: str, sizes: list[int], precisions: list[str], phi: float, cpp: float,
           edmd_collisions: int, out: Path) -> None:
    """One device: for each N and precision, stepped timed over ``cpp`` collisions per particle
    and its T, R at a fixed time; edmd timed over ``edmd_collisions`` collisions."""
    from granular import theory
    from granular.engines import make_engine
    from granular.initial import make_initial_state
    from granular.run import init_taichi
    from granular.scene import load_scene_text

    init_taichi(arch)
    rows = []
    for n in sizes:
        for precision in precisions:
            scene = load_scene_text(SCENE.format(n=n, phi=phi, seed=1, precision=precision), f"gpu_check_{n}")
            t0 = time.perf_counter()
            eng = make_engine("stepped", make_initial_state(scene), scene)
            setup = time.perf_counter() - t0
            t_check = 2.0 * theory.mean_free_time(phi, 1.0)  # about one collision per particle
            t0 = time.perf_counter()
            eng.advance(until_time=t_check)
            first = time.perf_counter() - t0  # includes loading (or compiling) the kernels
            T, R = eng.temperatures()
            c0, s0 = eng.counters(), eng.collisions
            t0 = time.perf_counter()
            eng.advance(until_collisions=s0 + int(cpp * n / 2))
            wall = time.perf_counter() - t0
            c1 = eng.counters()
            steps = c1["steps"] - c0["steps"]
            launches = c1["launches_per_step"] * c1["steps"] - c0["launches_per_step"] * c0["steps"]
            rounds = c1["rounds"] - c0["rounds"]
            row = dict(n=n, arch=arch, precision=precision, setup_s=setup, check_time=t_check, T=T, R=R,
                       collisions_at_check=s0, first_advance_s=first,
                       stepped_rate=(eng.collisions - s0) / wall, stepped_wall_s=wall,
                       host_ms_per_step=1e3 * wall / max(steps, 1), steps=steps,
                       launches_per_step=launches / max(steps, 1), rounds_per_step=rounds / max(steps, 1),
                       rounds_per_launch=rounds / max(launches, 1),
                       bytes_per_sphere=eng.memory_bytes()["total"] / n,
                       counters={k: v for k, v in c1.items() if isinstance(v, (int, float, str))})
            del eng
            if precision == precisions[0]:
                ed = make_engine("edmd", make_initial_state(scene), scene)
                ed.advance(until_collisions=1000)  # compile
                e0, t0 = ed.collisions, time.perf_counter()
                ed.advance(until_collisions=e0 + edmd_collisions)
                row["edmd_rate"] = (ed.collisions - e0) / (time.perf_counter() - t0)
                row["edmd_bytes_per_sphere"] = ed.memory_bytes()["total"] / n
                del ed
            rows.append(row)
            print(json.dumps(row, default=float), flush=True)
            (out / f"rows_{arch}.json").write_text(json.dumps(rows, indent=1, default=float))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, nargs="+", default=[100_000, 1_000_000, 10_000_000])
    ap.add_argument("--precision", nargs="+", default=["f64", "f32"], choices=["f64", "f32"])
    ap.add_argument("--phi", type=float, default=0.1)
    ap.add_argument("--cpp", type=float, default=2.0, help="collisions per particle timed")
    ap.add_argument("--edmd-collisions", type=int, default=200_000)
    ap.add_argument("--cpu-max-n", type=int, default=1_000_000)
    ap.add_argument("--gpu-arch", default="gpu", help="'gpu' (CUDA); 'cpu' tries the script without one")
    ap.add_argument("--out", type=Path, default=Path("renders/gpu_check"))
    ap.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    if args.worker:
        worker(args.worker, args.n, args.precision, args.phi, args.cpp, args.edmd_collisions, args.out)
        return
    results = {}
    for label, arch, sizes in (("device", args.gpu_arch, args.n),
                               ("cpu", "cpu", [n for n in args.n if n <= args.cpu_max_n])):
        if not sizes:
            continue
        cmd = [sys.executable, __file__, "--worker", arch, "--n", *map(str, sizes), "--precision",
               *args.precision, "--phi", str(args.phi), "--cpp", str(args.cpp), "--edmd-collisions",
               str(args.edmd_collisions), "--out", str(args.out)]
        subprocess.run(cmd, check=True)
        results[label] = {(r["n"], r["precision"]): r
                          for r in json.loads((args.out / f"rows_{arch}.json").read_text())}
    lines = [f"# GPU check ({platform.node()}, device arch {args.gpu_arch})", "",
             "| N | precision | stepped M coll/s | edmd M coll/s | stepped / edmd | host ms / step | "
             "launches / step | rounds / step | rounds / launch | bytes / sphere (edmd) | T, R at t_check vs CPU | "
             "agree |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for (n, precision), d in results["device"].items():
        c = results.get("cpu", {}).get((n, precision))
        if c is None:
            cmp, ok = "no CPU run", ""
        else:
            dT, dR = d["T"] / c["T"] - 1.0, d["R"] / c["R"] - 1.0
            cmp = f"{dT:+.2e}, {dR:+.2e}"
            ok = "yes" if max(abs(dT), abs(dR)) < AGREEMENT[precision] else "NO"
        edmd = results["device"].get((n, args.precision[0]), {})
        e_rate = edmd.get("edmd_rate", float("nan"))
        lines.append(f"| {n} | {precision} | {d['stepped_rate'] / 1e6:.3f} | {e_rate / 1e6:.3f} | "
                     f"{d['stepped_rate'] / e_rate:.2f} | {d['host_ms_per_step']:.2f} | "
                     f"{d['launches_per_step']:.2f} | {d['rounds_per_step']:.2f} | {d['rounds_per_launch']:.2f} | "
                     f"{d['bytes_per_sphere']:.0f} ({edmd.get('edmd_bytes_per_sphere', float('nan')):.0f}) | "
                     f"{cmp} | {ok} |")
    (args.out / "gpu_check.md").write_text("\n".join(lines) + "\n")
    (args.out / "gpu_check.json").write_text(json.dumps({k: {f"{n} {p}": r for (n, p), r in v.items()}
                                                         for k, v in results.items()}, indent=1, default=float))
    print("\n".join(lines))


if __name__ == "__main__":
    main()

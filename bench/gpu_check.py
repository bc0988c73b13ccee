"""The GPU check of the stepped engine, for a machine with an NVIDIA GPU.

For N = 1e5, 1e6, 1e7 (rough inelastic gas, e = 0.9, beta = 0, phi = 0.1, one seed each) it
times ``stepped`` (exact, default step) and ``edmd`` on CUDA, and checks that stepped's T and
R at a fixed physical time agree with the CPU run of the same seed and initial state. The
lattice start is not melted (melting runs edmd, serial: hopeless on a GPU at N = 1e7), and
velocities and spins come from numpy, so both devices start from the same bits.

    python bench/gpu_check.py --out renders/gpu_check            # on the GPU machine
    python bench/gpu_check.py --n 3000 10000 --gpu-arch cpu      # the same script, CPU twice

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
[run]
until_collisions_per_particle = 1
"""
# agreement of T and R between the devices at the check time: trajectories part ways by
# round-off (fused multiply-adds differ), so the averages agree to their statistics, not bits
AGREEMENT = 1e-3


def worker(arch: str, sizes: list[int], phi: float, cpp: float, edmd_collisions: int, out: Path) -> None:
    """One device: for each N, stepped timed over ``cpp`` collisions per particle and its T, R
    at a fixed time; edmd timed over ``edmd_collisions`` collisions (serial on any device)."""
    from granular import theory
    from granular.engines import make_engine
    from granular.initial import make_initial_state
    from granular.run import init_taichi
    from granular.scene import load_scene_text

    init_taichi(arch)
    rows = []
    for n in sizes:
        scene = load_scene_text(SCENE.format(n=n, phi=phi, seed=1), f"gpu_check_{n}")
        t0 = time.perf_counter()
        eng = make_engine("stepped", make_initial_state(scene), scene)
        setup = time.perf_counter() - t0
        mft = theory.mean_free_time(phi, 1.0)
        t_check = 2.0 * mft  # about one collision per particle (the unmelted lattice collides less)
        t0 = time.perf_counter()
        eng.advance(until_time=t_check)
        first = time.perf_counter() - t0  # includes the first compile of the kernels
        T, R = eng.temperatures()
        c0, t0 = eng.collisions, time.perf_counter()
        eng.advance(until_collisions=c0 + int(cpp * n / 2))
        wall = time.perf_counter() - t0
        row = dict(n=n, arch=arch, setup_s=setup, check_time=t_check, T=T, R=R,
                   collisions_at_check=c0, first_advance_s=first,
                   stepped_rate=(eng.collisions - c0) / wall, stepped_wall_s=wall,
                   counters={k: v for k, v in eng.counters().items() if isinstance(v, (int, float, str))})
        del eng
        ed = make_engine("edmd", make_initial_state(scene), scene)
        ed.advance(until_collisions=1000)  # compile
        c0, t0 = ed.collisions, time.perf_counter()
        ed.advance(until_collisions=c0 + edmd_collisions)
        row["edmd_rate"] = (ed.collisions - c0) / (time.perf_counter() - t0)
        del ed
        rows.append(row)
        print(json.dumps(row, default=float), flush=True)
        (out / f"rows_{arch}.json").write_text(json.dumps(rows, indent=1, default=float))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, nargs="+", default=[100_000, 1_000_000, 10_000_000])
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
        worker(args.worker, args.n, args.phi, args.cpp, args.edmd_collisions, args.out)
        return
    results = {}
    for label, arch, sizes in (("device", args.gpu_arch, args.n),
                               ("cpu", "cpu", [n for n in args.n if n <= args.cpu_max_n])):
        if not sizes:
            continue
        cmd = [sys.executable, __file__, "--worker", arch, "--n", *map(str, sizes), "--phi", str(args.phi),
               "--cpp", str(args.cpp), "--edmd-collisions", str(args.edmd_collisions), "--out", str(args.out)]
        subprocess.run(cmd, check=True)
        results[label] = {r["n"]: r for r in json.loads((args.out / f"rows_{arch}.json").read_text())}
    lines = [f"# GPU check ({platform.node()}, device arch {args.gpu_arch})", "",
             "| N | stepped M coll/s | edmd M coll/s | stepped / edmd | T, R at t_check vs CPU | agree |",
             "|---|---|---|---|---|---|"]
    for n, d in results["device"].items():
        c = results.get("cpu", {}).get(n)
        if c is None:
            cmp, ok = "no CPU run", ""
        else:
            dT, dR = d["T"] / c["T"] - 1.0, d["R"] / c["R"] - 1.0
            cmp, ok = f"{dT:+.2e}, {dR:+.2e}", "yes" if max(abs(dT), abs(dR)) < AGREEMENT else "NO"
        lines.append(f"| {n} | {d['stepped_rate'] / 1e6:.3f} | {d['edmd_rate'] / 1e6:.3f} | "
                     f"{d['stepped_rate'] / d['edmd_rate']:.2f} | {cmp} | {ok} |")
    (args.out / "gpu_check.md").write_text("\n".join(lines) + "\n")
    (args.out / "gpu_check.json").write_text(json.dumps(results, indent=1, default=float))
    print("\n".join(lines))


if __name__ == "__main__":
    main()

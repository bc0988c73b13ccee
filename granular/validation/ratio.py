"""The asymptotic ratio R/T on a grid of (e, beta) against the Maxwellian theory
(docs/model.md, asymptotic ratio), measured in a dilute box well below the critical size.

Each run starts at R(0)/T(0) = r (the theory's value) and runs in collisions per particle
until the slower mode has died out: the ratio relaxes as exp(-|l1 - l2| s), l1, l2 the
eigenvalues of the rate matrix, so the run settles for SETTLE_EFOLDS / |l1 - l2| and then
averages R/T over a window of WINDOW_EFOLDS / |l1 - l2| (at least MIN_WINDOW).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import theory
from ..plots import plt
from ..scene import scene_text
from .ensemble import by_group, homogeneous, incomplete_note, mean_error, pm, stack
from .jobs import Job

GRID_E = (0.3, 0.5, 0.7, 0.9)
GRID_BETA = (-0.95, -0.5, 0.0, 0.5, 0.95)
PHI = 0.01
K = 0.4
SETTLE_EFOLDS = 8.0
WINDOW_EFOLDS = 4.0
MIN_WINDOW = 20.0
MAX_RUN = 400.0          # collisions per particle


def schedule(e: float, beta: float) -> tuple[float, float]:
    """(settle, window) in collisions per particle for one grid point."""
    lam = np.linalg.eigvalsh(theory.rate_matrix(e, beta, K))
    gap = abs(lam[1] - lam[0])
    settle = min(SETTLE_EFOLDS / gap, MAX_RUN / 2)
    window = min(max(WINDOW_EFOLDS / gap, MIN_WINDOW), MAX_RUN - settle)
    return settle, window


def jobs(quick: bool) -> list[Job]:
    n, seeds = (500, 3) if quick else (2000, 6)
    out = []
    for e in GRID_E:
        for beta in GRID_BETA:
            settle, window = schedule(e, beta)
            r = theory.asymptotic_ratio(e, beta, K)
            every = max(0.5, round((settle + window) / 200, 1))
            for seed in range(1, seeds + 1):
                text = scene_text(n, PHI, e, beta, k=K, seed=seed, T=1.0, R=r, extra="tc = 1e-4",
                                  until=f"until_collisions_per_particle = {settle + window:.6g}")
                out.append(Job("ratio", f"e={e:g} beta={beta:g}", seed, text, every_collisions=every,
                               params={"e": e, "beta": beta, "n": n, "settle": settle, "window": window}))
    return out


def report(results: list[dict], planned: int, out: Path) -> tuple[str, str]:
    """Markdown of the section (writes ratio_grid.png) and its one-line headline."""
    lines = ["## The asymptotic ratio R/T on a grid of (e, beta)", "", incomplete_note(len(results), planned)]
    groups = by_group([r for r in results if r["error"] is None])
    if not groups:
        return "\n".join(lines + ["No runs finished yet.", ""]), "no runs finished yet"
    rows, points = [], []
    for group, runs in sorted(groups.items(), key=lambda kv: (kv[1][0]["job"]["params"]["e"],
                                                              kv[1][0]["job"]["params"]["beta"])):
        p = runs[0]["job"]["params"]
        s, ratio = stack(runs, "collisions_per_particle"), (stack(runs, "temperature_rotational")
                                                            / stack(runs, "temperature_translational"))
        # a run cut short of its schedule (a test, or an interrupted run) averages its last quarter
        window = s[0] >= min(p["settle"], 0.75 * s[0, -1]) - 1e-9
        plateaus = ratio[:, window].mean(axis=1)
        m, err = mean_error(plateaus)
        r = theory.asymptotic_ratio(p["e"], p["beta"], K)
        ok, density, flow = homogeneous(runs)
        dev = m / r - 1
        points.append((p["e"], p["beta"], dev, err / r, ok))
        rows.append(f"| {p['e']:g} | {p['beta']:g} | {pm(m, err)} | {r:.4g} | {dev * 100:+.1f} +- {err / r * 100:.1f} % | "
                    f"{p['settle']:.0f} + {p['window']:.0f} | {density:.2f} / {flow:.2f}"
                    + ("" if ok else " **not homogeneous**") + " |")
    n, seeds = runs[0]["job"]["params"]["n"], len(runs)
    fig, ax = plt.subplots(figsize=(7, 4.2), constrained_layout=True)
    for i, e in enumerate(GRID_E):
        sel = sorted([q for q in points if q[0] == e], key=lambda q: q[1])
        if sel:
            b, d, de = (np.array([q[j] for q in sel]) for j in (1, 2, 3))
            ax.errorbar(b + 0.01 * (i - 1.5), 100 * d, yerr=100 * de, fmt="o-", ms=4, label=f"e = {e:g}")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("tangential restitution beta")
    ax.set_ylabel("measured R/T / Maxwellian r - 1  (%)")
    ax.set_title(f"Asymptotic R/T against the Maxwellian theory (N = {n}, phi = {PHI}, {seeds} seeds)", fontsize=9)
    ax.legend(fontsize=8)
    fig.savefig(out / "ratio_grid.png", dpi=110)
    plt.close(fig)
    devs = np.array([q[2] for q in points])
    lines += ["![R/T against the Maxwellian theory](ratio_grid.png)", "",
              f"N = {n} at phi = {PHI} (box edge {theory.box_length(n, PHI):.0f}, below half the critical size for "
              f"every point of the grid), k = {K}, TC on (t_c = 1e-4), {seeds} seeds per point. Each run starts at "
              "R/T = r, settles for 8 e-folds of the slow mode, then R/T is averaged over a window of 4 e-folds "
              "(at least 20 collisions per particle); error bars: standard error over seeds.", "",
              "| e | beta | R/T measured | Maxwellian r | deviation | settle + window (coll./particle) | "
              "density / flow index |", "|---|---|---|---|---|---|---|", *rows, "",
              f"Deviations range from {devs.min() * 100:+.1f} % to {devs.max() * 100:+.1f} % "
              f"(median {np.median(devs) * 100:+.1f} %). The Maxwellian closure ignores velocity-spin "
              "correlations and non-Gaussian tails; docs/model.md expects deviations of a few percent.", ""]
    clustered = sum(1 for q in points if not q[4])
    headline = (f"R/T against the Maxwellian r on {len(points)} points of (e, beta): {devs.min() * 100:+.1f} % to "
                f"{devs.max() * 100:+.1f} % (median {np.median(devs) * 100:+.1f} %)"
                + (f"; {clustered} points not homogeneous" if clustered else "; all homogeneous"))
    return "\n".join(lines), headline

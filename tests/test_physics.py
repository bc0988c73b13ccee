"""Kinetic theory against the exact engine (docs/model.md, the two-temperature theory), on small
ensembles: the initial decay rates, and the settling of R/T at the Maxwellian ratio."""

import math

import numpy as np
import pytest

from granular import theory
from granular.engines import make_engine
from granular.initial import make_initial_state

from conftest import make_scene


def mean_and_error(values):
    values = np.asarray(values)
    return values.mean(), values.std(ddof=1) / math.sqrt(len(values))


@pytest.mark.parametrize("e,beta", [(0.5, 0.0), (0.9, 0.8), (0.3, -0.7)])
def test_initial_decay_rates(e, beta):
    """From T = R = T0: dT/ds and dR/ds (collision-count form, free of g(a)) and dT/dt, dR/dt
    (Enskog time form, docs/model.md, initial rates), each within its statistical error."""
    n, s1, k, phi = 4000, 0.3, 0.4, 0.05
    dT_s, dR_s, dT_t, dR_t, times = [], [], [], [], []
    for seed in range(1, 6):
        scene = make_scene(n=n, phi=phi, e=e, beta=beta, k=k, seed=seed)
        eng = make_engine("edmd", make_initial_state(scene), scene)
        eng.advance(until_collisions=round(s1 * n / 2))
        T, R = eng.temperatures()
        s = eng.collisions_per_particle
        dT_s.append((T - 1.0) / s)
        dR_s.append((R - 1.0) / s)
        dT_t.append((T - 1.0) / eng.time)
        dR_t.append((R - 1.0) / eng.time)
        times.append(eng.time)
    # theory: the closed form over the same interval (includes the small curvature)
    Ts, Rs = theory.temperatures_vs_collisions(s1, e, beta, k, 1.0, 1.0)
    t_mean = float(np.mean(times))
    Tt, Rt = theory.temperatures_vs_time(t_mean, e, beta, k, phi, 1.0, 1.0)
    for measured, expected in ((dT_s, (Ts - 1) / s1), (dR_s, (Rs - 1) / s1)):
        mean, err = mean_and_error(measured)
        print(f"e={e} beta={beta}: d/ds {mean:.4f} +- {err:.4f}, theory {expected:.4f}")
        assert abs(mean - expected) < 4 * err + 0.01 * abs(expected) + 1e-3
    dT0, dR0 = theory.initial_rates(e, beta, k, phi, 1.0)
    for measured, expected, rate0 in ((dT_t, (Tt - 1) / t_mean, dT0), (dR_t, (Rt - 1) / t_mean, dR0)):
        mean, err = mean_and_error(measured)
        print(f"e={e} beta={beta}: d/dt {mean:.4f} +- {err:.4f}, theory {expected:.4f} (at t = 0: {rate0:.4f})")
        # Enskog's g(a) enters here: allow 2 % besides 4 sigma
        assert abs(mean - expected) < 4 * err + 0.02 * abs(expected) + 1e-3


@pytest.mark.parametrize("e,beta,s_settle", [(0.9, 0.0, 30.0), (0.5, 1.0, 15.0)])
def test_ratio_settles_near_the_maxwellian_value(e, beta, s_settle):
    """R/T against collisions per particle settles within 10 % of r (the theory is
    approximate, docs/model.md); the measured plateau is printed with its error bar."""
    r = theory.asymptotic_ratio(e, beta, 0.4)
    plateaus = []
    for seed in (1, 2, 3):
        scene = make_scene(n=1000, phi=0.02, e=e, beta=beta, seed=seed)
        eng = make_engine("edmd", make_initial_state(scene), scene)
        eng.advance(until_collisions=round(s_settle * 500))
        ratios = []
        for k in range(1, 11):
            eng.advance(until_collisions=round((s_settle + k) * 500))
            T, R = eng.temperatures()
            ratios.append(R / T)
        plateaus.append(np.mean(ratios))
    mean, err = mean_and_error(plateaus)
    print(f"e={e} beta={beta}: R/T plateau {mean:.4f} +- {err:.4f}, Maxwellian theory {r:.4f}, "
          f"deviation {(mean / r - 1) * 100:+.1f} %")
    assert abs(mean / r - 1) < 0.10

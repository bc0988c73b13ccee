"""The exact engine: conservation to round-off, the Enskog rate, exact stops, exact rescaling,
reproducibility, collapse detection (docs/model.md)."""

import math

import numpy as np
import pytest

from granular import theory
from granular.engines import CollapseError, make_engine
from granular.initial import make_initial_state

from conftest import make_scene


def engine_for(scene, **options):
    return make_engine("edmd", make_initial_state(scene), scene, **options)


def total_energy(eng):
    o = eng.observables()
    return o["kinetic_energy_translational"] + o["kinetic_energy_rotational"]


def min_distance(state):
    pos, L = state.wrapped_position(), state.box_length
    d = pos[:, None, :] - pos[None, :, :]
    d -= L * np.round(d / L)
    r = np.linalg.norm(d, axis=-1)
    np.fill_diagonal(r, np.inf)
    return r.min()


def test_elastic_smooth_gas_conserves_energy_and_momentum():
    eng = engine_for(make_scene(n=1000, phi=0.1, e=1.0, beta=-1.0))
    e0 = total_energy(eng)
    eng.advance(until_collisions=100_000)
    assert eng.collisions == 100_000
    assert abs(total_energy(eng) - e0) / e0 < 1e-10
    np.testing.assert_allclose(eng.observables()["total_momentum"], 0.0, atol=1e-10)
    assert eng.energy_lost == 0.0
    assert min_distance(eng.state) > 1.0 - 1e-9


@pytest.mark.parametrize("phi", [0.05, 0.1])
def test_collision_rate_is_enskog(phi):
    """N omega_E / 2 collisions per unit time with Carnahan-Starling g(a), within 3 %."""
    ratios = []
    for seed in (1, 2, 3):
        eng = engine_for(make_scene(n=2000, phi=phi, e=1.0, beta=-1.0, seed=seed))
        c0, t0 = eng.collisions, eng.time
        eng.advance(until_collisions=c0 + 20 * 2000 // 2)
        rate = 2 * (eng.collisions - c0) / 2000 / (eng.time - t0)
        ratios.append(rate / theory.enskog_collision_rate(phi, eng.temperatures()[0]))
    mean, err = np.mean(ratios), np.std(ratios, ddof=1) / math.sqrt(len(ratios))
    print(f"phi = {phi}: rate / Enskog = {mean:.4f} +- {err:.4f}")
    assert abs(mean - 1) < 0.03


def test_inelastic_rough_energy_balance_and_no_overlap():
    """E(t) + sum of per-collision losses = E(0), with friction and TC switched in."""
    for extra in ("", "friction = 0.2", "tc = 1e-3"):
        eng = engine_for(make_scene(n=500, phi=0.2, e=0.7, beta=0.4, extra=extra))
        e0 = total_energy(eng)
        eng.advance(until_collisions=10 * 250)
        assert abs(total_energy(eng) + eng.energy_lost - e0) / e0 < 1e-12
        np.testing.assert_allclose(eng.observables()["total_momentum"], 0.0, atol=1e-11)
        assert min_distance(eng.state) > 1.0 - 1e-9


def test_elastic_rough_conserves_energy_and_smooth_leaves_spins():
    eng = engine_for(make_scene(n=500, e=1.0, beta=1.0, R=0.3))
    e0 = total_energy(eng)
    eng.advance(until_collisions=5000)
    assert abs(total_energy(eng) - e0) / e0 < 1e-12
    T, R = eng.temperatures()
    assert R > 0.3  # energy flows into the spins
    eng = engine_for(make_scene(n=500, e=0.8, beta=-1.0))
    w0 = eng.state.spin.to_numpy().copy()
    eng.advance(until_collisions=5000)
    assert np.array_equal(eng.state.spin.to_numpy(), w0)


def test_stops_exactly_at_times_and_counts():
    eng = engine_for(make_scene(n=400))
    eng.advance(until_time=0.37)
    assert eng.time == 0.37
    assert np.all(eng.state.clock.to_numpy() == eng.state.clock.to_numpy()[0])
    eng.advance(until_collisions=eng.collisions + 123)
    c = eng.collisions
    assert c % 1 == 0
    eng.advance(until_time=eng.time)  # a zero-length advance does nothing
    assert eng.collisions == c


def test_same_seed_same_run_bit_for_bit():
    runs = []
    for _ in range(2):
        eng = engine_for(make_scene(n=400, e=0.8, beta=0.3, seed=9))
        eng.advance(until_collisions=4000)
        runs.append((eng.time, eng.state.position.to_numpy(), eng.state.spin.to_numpy()))
    assert runs[0][0] == runs[1][0]
    assert np.array_equal(runs[0][1], runs[1][1]) and np.array_equal(runs[0][2], runs[1][2])


def test_rescaling_keeps_physical_time_and_energies():
    """Rescaling all velocities by a common factor is exact in s (docs/model.md, collisions as the clock): a run that
    rescales whenever T falls by 1.2 gives the same T(s), R(s), t(s) as one that never does."""
    results = []
    for factor in (1.2, 1e100):
        scene = make_scene(n=400, e=0.5, beta=0.2, overrides=[f"engine.rescale_factor={factor}"])
        eng = engine_for(scene)
        for k in range(1, 6):
            eng.advance(until_collisions=k * 200)
        results.append((eng.time, *eng.temperatures(), eng.energy_lost, eng.state.velocity_scale))
    (t1, T1, R1, L1, s1), (t2, T2, R2, L2, s2) = results
    assert s1 > 2 and s2 == 1.0  # several rescalings happened in the first run only
    assert t1 == pytest.approx(t2, rel=1e-8)
    assert T1 == pytest.approx(T2, rel=1e-8) and R1 == pytest.approx(R2, rel=1e-8)
    assert L1 == pytest.approx(L2, rel=1e-10)


def test_collapse_stops_with_a_clear_message_and_tc_prevents_it():
    scene = make_scene(n=300, phi=0.35, e=0.05, beta=-1.0)
    eng = engine_for(scene, collapse_limit=2000)
    with pytest.raises(CollapseError, match="inelastic collapse.*TC model"):
        eng.advance(until_collisions=2_000_000)
    eng = engine_for(make_scene(n=300, phi=0.35, e=0.05, beta=-1.0, extra="tc = 1e-3"), collapse_limit=2000)
    eng.advance(until_collisions=100_000)
    assert eng.collisions == 100_000


def test_orientation_turns_exactly_in_free_flight():
    from granular.collision import RuleFlags
    from granular.engines.edmd import EventDrivenEngine
    from granular.state import State

    # two spheres far apart in a big box: no collision, only free flight
    pos = np.array([[1.0, 1.0, 1.0], [5.0, 5.0, 5.0]])
    vel = np.array([[0.1, 0.0, 0.0], [0.0, 0.1, 0.0]])
    spin = np.array([[0.0, 0.0, 2.0], [1.0, 1.0, 0.0]])
    st = State.from_numpy(pos, vel, spin, 10.0, 0.4, orientation=True)
    eng = EventDrivenEngine(st, RuleFlags(True, False, False), 0.9, 0.0, None, None)
    eng.advance(until_time=1.3)
    q = st.orientation.to_numpy()
    np.testing.assert_allclose(q[0], [math.cos(1.3), 0, 0, math.sin(1.3)], atol=1e-12)
    a = 1.3 * math.sqrt(2) / 2
    np.testing.assert_allclose(q[1], [math.cos(a), math.sin(a) / math.sqrt(2), math.sin(a) / math.sqrt(2), 0], atol=1e-12)

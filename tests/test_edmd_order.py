"""edmd's memory order: renumbering the slots in cell order changes no event. A run that
renumbers often and one that never does give the same collisions, at the same times, bit for
bit, and publish the same state (docs/performance.md, edmd)."""

import numpy as np
import pytest

from granular.collision import RuleFlags
from granular.engines.edmd import EventDrivenEngine
from granular.initial import make_initial_state

from conftest import make_scene


def _engine(scene, state, sort_every, record):
    c = scene.collision
    return EventDrivenEngine(state, RuleFlags(rough=c.rough, friction=c.friction is not None, tc=c.tc is not None),
                             c.normal_restitution, c.tangential_restitution, c.friction, c.tc,
                             rescale_factor=1e100, sort_every=sort_every, record_collisions=record)


def _copy(state):
    from granular.state import State

    st = State.from_numpy(state.position.to_numpy(), state.velocity.to_numpy(), state.spin.to_numpy(),
                          state.box_length, state.inertia_factor, orientation=True)
    return st


@pytest.mark.parametrize("extra", ["", "friction = 0.3\ntc = 1e-2"])
def test_renumbered_run_has_the_same_collisions_bit_for_bit(extra):
    """Over the first 4 collisions per particle of an inelastic rough gas (with orientations,
    and with Walton friction and TC), renumbering every 0.3 collisions per particle leaves every
    collision, its time, the state and the energy lost exactly as in a run that never renumbers."""
    n = 1200
    scene = make_scene(n=n, phi=0.3, e=0.8, beta=0.2, extra=extra)
    start = make_initial_state(scene)
    stops = [(np.inf, 700), (1.0, np.inf), (np.inf, 2 * n)]
    runs = []
    for sort_every in (None, 0.3):
        eng = _engine(scene, _copy(start), sort_every, record=2 * n)
        for t, c in stops:
            eng.advance(until_time=t, until_collisions=c, sync=False)
        eng.synchronise()
        runs.append(eng)
    plain, renumbered = runs
    assert plain.sorts == 0 and renumbered.sorts >= 12
    a, b = plain.collision_record(), renumbered.collision_record()
    assert len(a) == len(b) == 2 * n
    assert np.array_equal(a, b)  # times and pairs, bit for bit
    assert plain.counters()["events"] == renumbered.counters()["events"]
    assert plain.time == renumbered.time and plain.energy_lost == renumbered.energy_lost
    for key in ("position", "velocity", "spin", "clock", "orientation"):
        assert np.array_equal(getattr(plain.state, key).to_numpy(), getattr(renumbered.state, key).to_numpy()), key
    assert len(set(map(tuple, a[:, 1:].astype(int)))) > n // 2  # many distinct pairs


def test_collision_record_names_state_spheres():
    """The record holds each collision once, as (time, lower, higher sphere of the State), in
    time order; the spheres of a recorded collision touch at its time."""
    n = 400
    scene = make_scene(n=n, phi=0.2, e=1.0, beta=-1.0)
    eng = _engine(scene, make_initial_state(scene), 0.5, record=50)
    eng.advance(until_collisions=50)
    rec = eng.collision_record()
    assert rec.shape == (50, 3) and np.all(np.diff(rec[:, 0]) >= 0) and np.all(rec[:, 1] < rec[:, 2])
    eng.advance(until_time=rec[-1, 0])  # the last recorded collision's time
    r = eng.state.wrapped_position()
    i, j = rec[-1, 1:].astype(int)
    d = r[j] - r[i]
    d -= eng.state.box_length * np.round(d / eng.state.box_length)
    assert np.linalg.norm(d) == pytest.approx(1.0, abs=1e-9)

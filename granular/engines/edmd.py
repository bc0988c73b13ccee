"""The exact engine: serial event-driven MD, compiled into Taichi kernels (design.md, edmd).

One scheduled event per particle (Smallenburg-style): the earlier of its next cell crossing
and its earliest predicted collision, kept in a complete binary tree (a tournament over
particles) so the next event is the root. Collision counters discard stale events: the
collision stored for i with partner j is valid only while j's counter equals the value
seen at prediction. Particle states are delayed (each carries its own clock).

Memory layout, chosen by measurement (a prediction is bound by cache misses, one per array
touched): each sphere's data sit in three records, ``kin`` (position, velocity, clock, and
one ``link`` slot holding bit for bit the next sphere of its cell list and its own collision
counter: 64 bytes, one cache line), ``info`` (cell coordinates, crossing direction,
collision partner, partner's counter seen) and ``times`` (predicted collision and
crossing). A cell walk thus reads one record per candidate, counter included. The cells
are singly linked lists (a cell holds a sphere or two, so unlinking walks from the head).
A scan gathers the heads of its cells first, without branches, and walks only the
non-empty ones. The engine copies the particles back into the shared :class:`State`
whenever it stops (``export``), so observers see ordinary arrays.

Read top to bottom in the order things happen: free flight, cells, prediction, the tree,
collision, the event loop. All of it is f64. Kernels take arrays as arguments, so they
compile once per rule (``RuleFlags``) and serve every box size.
"""

import math

import numpy as np
import taichi as ti

from ..collision import resolve
from ..motion import contact_time, turn_quaternion
from ..state import vec3, vec4
from . import tournament
from .base import CollapseError, Engine
from .. import theory

vec8 = ti.types.vector(8, ti.f64)
ivec3 = ti.types.vector(3, ti.i32)
i32a = ti.types.ndarray(dtype=ti.i32, ndim=1)
f64a = ti.types.ndarray(dtype=ti.f64, ndim=1)
i64a = ti.types.ndarray(dtype=ti.i64, ndim=1)
vec3a = ti.types.ndarray(dtype=vec3, ndim=1)
vec4a = ti.types.ndarray(dtype=vec4, ndim=1)
vec8a = ti.types.ndarray(dtype=vec8, ndim=1)
ivec3a = ti.types.ndarray(dtype=ivec3, ndim=1)
ivec8 = ti.types.vector(8, ti.i32)
vec2 = ti.types.vector(2, ti.f64)
ivec8a = ti.types.ndarray(dtype=ivec8, ndim=1)
vec2a = ti.types.ndarray(dtype=vec2, ndim=1)

INF = math.inf
NONE = -1  # end of a cell list / no partner

# Fields of the per-sphere records kin (f64), info (i32) and times (f64).
K_CLOCK, K_LINK = 6, 7
I_CROSS_DIR, I_PARTNER, I_SEEN = 3, 4, 5
T_COLLISION, T_CROSSING = 0, 1
# Indices into the small arrays ``box`` (f64) and ``counters`` (i64).
B_L, B_CELL, B_NOW, B_E, B_BETA, B_MU, B_K, B_TC, B_EPOCH, B_SCALE, B_WINDOW = range(11)
C_COLLISIONS, C_CROSSINGS, C_STALE, C_STATUS, C_STATUS_INFO, C_EVENTS = range(6)
STATUS_OK, STATUS_COLLAPSE = 0, 1


# --------------------------------------------------------------------------- free flight
# kin[i] = (x, y, z, vx, vy, vz, clock, link): r_i(t) = r + v (t - clock).
@ti.func
def r_of(k):
    return ti.Vector([k[0], k[1], k[2]])


@ti.func
def v_of(k):
    return ti.Vector([k[3], k[4], k[5]])


@ti.func
def link(nxt, count):
    """The last slot of kin, bit for bit: the next sphere of the cell list (low 32 bits) and
    the sphere's collision counter (high 32 bits). A prediction that walks a cell thus reads
    each candidate's counter from the record it loads anyway."""
    bits = (ti.cast(count, ti.i64) << 32) | ti.cast(ti.cast(nxt, ti.u32), ti.i64)
    return ti.bit_cast(bits, ti.f64)


@ti.func
def next_of(k):
    return ti.cast((ti.bit_cast(k[K_LINK], ti.i64) << 32) >> 32, ti.i32)


@ti.func
def count_of(k):
    return ti.cast(ti.bit_cast(k[K_LINK], ti.i64) >> 32, ti.i32)


@ti.func
def set_next(kin: vec8a, i, nxt):
    k = kin[i]
    k[K_LINK] = link(nxt, count_of(k))
    kin[i] = k


@ti.func
def set_kin(kin: vec8a, i, field: ti.template(), value):
    """kin[i][field] = value, as a whole-record store (component stores into vector arrays
    gave wrong results in this engine with Taichi 1.7.4; so for info too)."""
    k = kin[i]
    k[field] = value
    kin[i] = k


@ti.func
def bring_to(i, t, kin: vec8a, spin: vec3a, quat: vec4a, orientation: ti.template()):
    """Advance sphere i's delayed state to internal time t (w is constant in flight)."""
    k = kin[i]
    dt = t - k[K_CLOCK]
    for a in ti.static(range(3)):
        k[a] += k[3 + a] * dt
    k[K_CLOCK] = t
    kin[i] = k
    if ti.static(orientation):
        quat[i] = turn_quaternion(quat[i], spin[i], dt)


# --------------------------------------------------------------------------- cells
# Cells of edge L/ncell >= 1 (the diameter), as singly linked lists through kin[i][K_LINK].
# info[i][0:3] holds the cell's coordinates; flat index x + ncell (y + ncell z).
@ti.func
def cell_of(inf):
    return ti.Vector([inf[0], inf[1], inf[2]])


@ti.func
def flat(g, ncell):
    return g[0] + ncell * (g[1] + ncell * g[2])


@ti.func
def cell_insert(i, g, ncell, kin: vec8a, info: ivec8a, head: i32a):
    c = flat(g, ncell)
    set_next(kin, i, head[c])
    head[c] = i
    inf = info[i]
    for a in ti.static(range(3)):
        inf[a] = g[a]
    info[i] = inf


@ti.func
def cell_remove(i, ncell, kin: vec8a, info: ivec8a, head: i32a):
    """Unlink i from its cell's list, walking from the head: cells hold a sphere or two, and
    i is usually the head, so this touches fewer records than a doubly linked list."""
    c = flat(cell_of(info[i]), ncell)
    after = next_of(kin[i])
    j = head[c]
    if j == i:
        head[c] = after
    else:
        while True:
            kj = kin[j]
            nxt = next_of(kj)
            if nxt == i:
                kj[K_LINK] = link(after, count_of(kj))
                kin[j] = kj
                break
            j = nxt


@ti.func
def crossing(ri, vi, t, g, size):
    """(time, direction) at which a sphere at ri moving with vi leaves cell g;
    direction = 2 axis + (1 if upwards)."""
    best = INF
    direction = 0
    for axis in ti.static(range(3)):
        u = vi[axis]
        dt = INF
        d = 0
        if u > 0.0:
            dt = ((g[axis] + 1) * size - ri[axis]) / u
            d = 2 * axis + 1
        elif u < 0.0:
            dt = (g[axis] * size - ri[axis]) / u
            d = 2 * axis
        if dt < best:
            best = dt
            direction = d
    return t + ti.max(best, 0.0), direction


@ti.func
def wrap(x, ncell, L):
    """A neighbour cell coordinate wrapped into [0, ncell), and the image shift it implies."""
    shift = 0.0
    if x < 0:
        x += ncell
        shift = -L
    elif x >= ncell:
        x -= ncell
        shift = L
    return x, shift


# --------------------------------------------------------------------------- prediction
@ti.func
def pair_time(ri, vi, kj, t, shift):
    """Internal time of contact |r_j - r_i| = 1 at or after t, or inf (motion.contact_time).
    Sphere i is at (ri, vi) at time t; sphere j's record is kj and its image is displaced by
    ``shift``."""
    dv = v_of(kj) - vi
    dr = r_of(kj) + v_of(kj) * (t - kj[K_CLOCK]) + shift - ri
    return contact_time(dr, dv, t)


@ti.func
def scan_cells(i, t, g, lo, hi, kin: vec8a, head: i32a, ncell, L, best_time, best_partner, best_seen):
    """Earliest collision of i (brought to t, in cell g) with the spheres in cells lo..hi
    around g.

    Two passes, chosen by measurement: first the heads of the cells are gathered without
    branches into a short local list of the non-empty ones (their loads overlap, and most
    cells are empty), then only those lists are walked.
    """
    ki = kin[i]
    ri, vi = r_of(ki), v_of(ki)
    # wrapped neighbour coordinate and image shift per axis, for offsets -1, 0, 1
    w = ti.Matrix.zero(ti.i32, 3, 3)
    s = ti.Matrix.zero(ti.f64, 3, 3)
    for a in ti.static(range(3)):
        for o in ti.static(range(3)):
            w[a, o], s[a, o] = wrap(g[a] + o - 1, ncell, L)
    first = ti.Vector.zero(ti.i32, 27)  # heads of the non-empty cells
    code = ti.Vector.zero(ti.i32, 27)  # their offsets, 9 (dz+1) + 3 (dy+1) + dx+1
    m = 0
    for dz in range(lo[2], hi[2] + 1):
        for dy in range(lo[1], hi[1] + 1):
            row = ncell * (w[1, dy + 1] + ncell * w[2, dz + 1])
            for dx in range(lo[0], hi[0] + 1):
                h = head[row + w[0, dx + 1]]
                first[m] = h
                code[m] = 9 * (dz + 1) + 3 * (dy + 1) + dx + 1
                m += ti.select(h != NONE, 1, 0)
    for q in range(m):
        c = code[q]
        shift = ti.Vector([s[0, c % 3], s[1, (c // 3) % 3], s[2, c // 9]])
        j = first[q]
        while j != NONE:
            kj = kin[j]
            if j != i:
                tij = pair_time(ri, vi, kj, t, shift)
                if tij < best_time:
                    best_time = tij
                    best_partner = j
                    best_seen = count_of(kj)
            j = next_of(kj)
    return best_time, best_partner, best_seen


@ti.func
def predict(i, t, full, kin: vec8a, info: ivec8a, times: vec2a, head: i32a, ncell, size, L):
    """New crossing and collision prediction for i at t (i already brought to t).

    ``full`` scans all 27 cells; otherwise i just crossed in direction info[i][I_CROSS_DIR]
    and only the 9 newly adjacent cells are scanned, the stored collision kept if valid.
    """
    lo = ti.Vector([-1, -1, -1])
    hi = ti.Vector([1, 1, 1])
    best_time = INF
    best_partner = NONE
    best_seen = 0
    inf = info[i]
    if not full:
        p = inf[I_PARTNER]
        if p != NONE and count_of(kin[p]) == inf[I_SEEN]:
            best_time, best_partner, best_seen = times[i][T_COLLISION], p, inf[I_SEEN]
            d = inf[I_CROSS_DIR]
            side = 1 if d % 2 == 1 else -1
            for a in ti.static(range(3)):
                if a == d // 2:
                    lo[a] = side
                    hi[a] = side
    g = cell_of(inf)
    best_time, best_partner, best_seen = scan_cells(i, t, g, lo, hi, kin, head, ncell, L, best_time,
                                                    best_partner, best_seen)
    ki = kin[i]
    ct, cd = crossing(r_of(ki), v_of(ki), t, g, size)
    inf = info[i]
    inf[I_PARTNER] = best_partner
    inf[I_SEEN] = best_seen
    inf[I_CROSS_DIR] = cd
    info[i] = inf
    times[i] = ti.Vector([best_time, ct])


# --------------------------------------------------------------------------- the tree
@ti.func
def schedule(i, tree_time: f64a, tree_id: i32a, times: vec2a, leaves):
    """Sphere i's event is the earlier of its collision and its crossing (tournament.py)."""
    tournament.update(i, ti.min(times[i][T_COLLISION], times[i][T_CROSSING]), tree_time, tree_id, leaves)


# --------------------------------------------------------------------------- kernels
@ti.kernel
def load(pos: vec3a, vel: vec3a, kin: vec8a, info: ivec8a, head: i32a, box: f64a):
    """Pack the State into ``kin`` at internal time 0, positions wrapped into [0, L), and put
    every sphere in its cell (serially, so the lists are the same in every run)."""
    L = box[B_L]
    size = box[B_CELL]
    ncell = ti.cast(ti.round(L / size), ti.i32)
    for c in head:
        head[c] = NONE
    ti.loop_config(serialize=True)
    for i in range(pos.shape[0]):
        x = pos[i] - L * ti.floor(pos[i] / L)
        for a in ti.static(range(3)):
            if x[a] >= L:
                x[a] -= L
        v = vel[i]
        kin[i] = ti.Vector([x[0], x[1], x[2], v[0], v[1], v[2], 0.0, link(NONE, 0)], dt=ti.f64)
        info[i] = ti.Vector([0, 0, 0, 0, NONE, 0, 0, 0], dt=ti.i32)
        g = ti.min(ti.cast(ti.floor(x / size), ti.i32), ncell - 1)
        cell_insert(i, g, ncell, kin, info, head)


@ti.kernel
def export(t: ti.f64, kin: vec8a, pos: vec3a, vel: vec3a, spin: vec3a, clock: f64a, quat: vec4a,
           orientation: ti.template()):
    """Bring every sphere to internal time t (no event lies before t) and copy it to the State."""
    for i in kin:
        bring_to(i, t, kin, spin, quat, orientation)
        k = kin[i]
        pos[i] = r_of(k)
        vel[i] = v_of(k)
        clock[i] = t


@ti.kernel
def predict_all(kin: vec8a, info: ivec8a, times: vec2a, head: i32a, tree_time: f64a,
                tree_id: i32a, box: f64a, leaves: ti.i32):
    """Predict every sphere (in parallel; all clocks equal) and build the tree bottom-up."""
    L = box[B_L]
    size = box[B_CELL]
    ncell = ti.cast(ti.round(L / size), ti.i32)
    t = box[B_NOW]
    for i in kin:
        predict(i, t, True, kin, info, times, head, ncell, size, L)
    n = kin.shape[0]
    for leaf in range(leaves):
        tree_id[leaves + leaf] = leaf
        tree_time[leaves + leaf] = INF
        if leaf < n:
            tree_time[leaves + leaf] = ti.min(times[leaf][T_COLLISION], times[leaf][T_CROSSING])
    ti.loop_config(serialize=True)
    for k in range(leaves - 1):
        tournament.play(leaves - 1 - k, tree_time, tree_id)


@ti.kernel
def run_events(kin: vec8a, spin: vec3a, quat: vec4a, info: ivec8a, times: vec2a, head: i32a,
               tree_time: f64a, tree_id: i32a,
               last_collision: f64a, window_start: f64a, window_count: i32a,
               box: f64a, counters: i64a, energy_lost: f64a,
               leaves: ti.i32, t_stop: ti.f64, collision_stop: ti.i64, max_events: ti.i32,
               collapse_limit: ti.i32,
               rough: ti.template(), friction: ti.template(), tc: ti.template(),
               orientation: ti.template()) -> vec8:
    """Process events in time order, serially, until the next one lies after ``t_stop``,
    ``collision_stop`` collisions are done, ``max_events`` are processed, or a collapse.

    ``energy_lost[0]`` accumulates the physical loss (internal loss / velocity_scale^2).
    Returns (collisions, now, next event time, status, status info, energy lost, 0, 0):
    reading small arrays back costs about a millisecond each, a return value does not.
    Updates of global arrays are written as plain stores: ``+=`` on a global is an atomic.
    """
    L = box[B_L]
    size = box[B_CELL]
    ncell = ti.cast(ti.round(L / size), ti.i32)
    e, beta, mu, k, t_c = box[B_E], box[B_BETA], box[B_MU], box[B_K], box[B_TC]
    epoch, scale, window = box[B_EPOCH], box[B_SCALE], box[B_WINDOW]
    inv_scale2 = 1.0 / (scale * scale)
    ti.loop_config(serialize=True)
    for _ in range(max_events):
        i = tree_id[1]
        t = tree_time[1]
        if (t > t_stop or t == INF or counters[C_COLLISIONS] >= collision_stop
                or counters[C_STATUS] != STATUS_OK):
            break
        box[B_NOW] = t
        counters[C_EVENTS] = counters[C_EVENTS] + 1
        ti_ = times[i]
        if ti_[T_CROSSING] <= ti_[T_COLLISION]:
            # cell crossing: move to the neighbour cell, snapping to the face exactly
            bring_to(i, t, kin, spin, quat, orientation)
            d = info[i][I_CROSS_DIR]
            g = cell_of(info[i])
            for a in ti.static(range(3)):
                if a == d // 2:
                    x = 0.0
                    if d % 2 == 1:
                        g[a] += 1
                        x = g[a] * size
                        if g[a] == ncell:
                            g[a] = 0
                            x = 0.0
                    else:
                        g[a] -= 1
                        x = (g[a] + 1) * size
                        if g[a] < 0:
                            g[a] = ncell - 1
                            x = L
                    set_kin(kin, i, a, x)
            cell_remove(i, ncell, kin, info, head)
            cell_insert(i, g, ncell, kin, info, head)
            counters[C_CROSSINGS] = counters[C_CROSSINGS] + 1
            predict(i, t, False, kin, info, times, head, ncell, size, L)
            schedule(i, tree_time, tree_id, times, leaves)
        else:
            j = info[i][I_PARTNER]
            if count_of(kin[j]) != info[i][I_SEEN]:
                counters[C_STALE] = counters[C_STALE] + 1
                bring_to(i, t, kin, spin, quat, orientation)
                predict(i, t, True, kin, info, times, head, ncell, size, L)
                schedule(i, tree_time, tree_id, times, leaves)
            else:
                bring_to(i, t, kin, spin, quat, orientation)
                bring_to(j, t, kin, spin, quat, orientation)
                ki, kj = kin[i], kin[j]
                dr = r_of(kj) - r_of(ki)
                dr -= L * ti.round(dr / L)
                nrm = dr / dr.norm()
                t_phys = epoch + scale * t
                elastic = False
                if ti.static(tc):
                    elastic = (t_phys - last_collision[i] < t_c) or (t_phys - last_collision[j] < t_c)
                    last_collision[i] = t_phys
                    last_collision[j] = t_phys
                dv, dw, de = resolve(nrm, v_of(ki), v_of(kj), spin[i], spin[j], e, beta, mu, k,
                                     elastic, rough, friction)
                for a in ti.static(range(3)):
                    ki[3 + a] += dv[a]
                    kj[3 + a] -= dv[a]
                ki[K_LINK] = link(next_of(ki), count_of(ki) + 1)
                kj[K_LINK] = link(next_of(kj), count_of(kj) + 1)
                kin[i] = ki
                kin[j] = kj
                if ti.static(rough):
                    spin[i] = spin[i] + dw
                    spin[j] = spin[j] + dw
                energy_lost[0] = energy_lost[0] + de * inv_scale2
                counters[C_COLLISIONS] = counters[C_COLLISIONS] + 1
                # collapse watch: too many collisions of one sphere inside a short window
                for p in ti.static(range(2)):
                    q = i if p == 0 else j
                    if t - window_start[q] > window:
                        window_start[q] = t
                        window_count[q] = 0
                    window_count[q] = window_count[q] + 1
                    if window_count[q] > collapse_limit:
                        counters[C_STATUS] = STATUS_COLLAPSE
                        counters[C_STATUS_INFO] = q
                for p in ti.static(range(2)):
                    q = i if p == 0 else j
                    predict(q, t, True, kin, info, times, head, ncell, size, L)
                    schedule(q, tree_time, tree_id, times, leaves)
    return ti.Vector([ti.cast(counters[C_COLLISIONS], ti.f64), box[B_NOW], tree_time[1],
                      ti.cast(counters[C_STATUS], ti.f64), ti.cast(counters[C_STATUS_INFO], ti.f64),
                      energy_lost[0], 0.0, 0.0], dt=ti.f64)


@ti.kernel
def scale_velocities(factor: ti.f64, drift: vec3, kin: vec8a, spin: vec3a):
    """v <- (v - drift) factor and w <- w factor; clocks restart at 0 (all equal before).
    ``drift`` is the mean velocity, zero but for round-off (see Engine._begin_rescale)."""
    for i in kin:
        k = kin[i]
        for a in ti.static(range(3)):
            k[3 + a] = (k[3 + a] - drift[a]) * factor
        k[K_CLOCK] = 0.0
        kin[i] = k
        spin[i] = spin[i] * factor


class EventDrivenEngine(Engine):
    """Exact serial EDMD (see the module docstring).

    ``events_per_call`` bounds one kernel call; ``collapse_limit`` collisions of one sphere
    within ``collapse_window`` initial mean free times is taken for inelastic collapse.
    ``min_cell`` is the smallest cell edge (default: about 0.17 spheres per cell, at least 1).
    """

    name = "edmd"

    def __init__(self, *args, events_per_call: int = 4_000_000, collapse_limit: int = 10_000,
                 collapse_window: float = 1e-3, min_cell: float | None = None, **kwargs):
        super().__init__(*args, **kwargs)
        st = self.state
        n, L = st.n, st.box_length
        if min_cell is None:  # measured: fastest near 0.17 spheres per cell, never below a diameter
            min_cell = max(1.0, (0.17 * L ** 3 / n) ** (1.0 / 3.0))
        self.ncell = max(min(4, int(math.floor(L))), int(math.floor(L / min_cell)))
        if self.ncell < 4:
            raise ValueError(f"box edge {L:.3g} below 4 diameters: too few cells")
        self.cell_size = L / self.ncell
        self.leaves = 1 << max(1, (n - 1).bit_length())
        self.events_per_call = events_per_call
        self.collapse_limit = collapse_limit
        self.collapse_window = collapse_window
        phi = n * math.pi / (6 * L ** 3)
        self._window = collapse_window * theory.mean_free_time(phi, self.reference_temperature)

        def arr(dtype, size, value):
            a = ti.ndarray(dtype, shape=size)
            a.fill(value)
            return a

        self.kin = ti.Vector.ndarray(8, ti.f64, shape=n)
        self.info = ti.Vector.ndarray(8, ti.i32, shape=n)
        self.times = ti.Vector.ndarray(2, ti.f64, shape=n)
        self.head = arr(ti.i32, self.ncell ** 3, NONE)
        self.tree_time = arr(ti.f64, 2 * self.leaves, INF)
        self.tree_id = arr(ti.i32, 2 * self.leaves, 0)
        self.last_collision = arr(ti.f64, n if self.rule.tc else 1, -INF)  # physical time
        self.window_start, self.window_count = arr(ti.f64, n, -INF), arr(ti.i32, n, 0)
        self.counter_array = arr(ti.i64, 6, 0)
        self.energy_lost_array = arr(ti.f64, 1, 0.0)
        self.quat = st.orientation if st.orientation is not None else ti.Vector.ndarray(4, ti.f64, shape=1)
        self.box = ti.ndarray(ti.f64, shape=11)
        self._energy_lost = 0.0
        self._write_box()
        load(st.position, st.velocity, self.kin, self.info, self.head, self.box)
        self._predict_all()
        self._run(t_stop=0.0, collision_stop=0, max_events=0)  # compile now, outside timings
        self._export()

    # ------------------------------------------------------------------ helpers
    def _write_box(self) -> None:
        st = self.state
        values = [st.box_length, self.cell_size, self._now, self.normal_restitution,
                  self.tangential_restitution, self.friction, st.inertia_factor, self.tc,
                  self._epoch, st.velocity_scale, self._window]
        self.box.from_numpy(np.array(values, dtype=np.float64))

    def _predict_all(self) -> None:
        predict_all(self.kin, self.info, self.times, self.head, self.tree_time, self.tree_id,
                    self.box, self.leaves)

    def _run(self, t_stop: float, collision_stop: int, max_events: int) -> np.ndarray:
        st, r = self.state, self.rule
        return run_events(self.kin, st.spin, self.quat, self.info, self.times, self.head,
                   self.tree_time, self.tree_id, self.last_collision, self.window_start, self.window_count,
                   self.box, self.counter_array, self.energy_lost_array,
                   self.leaves, t_stop, collision_stop, max_events, self.collapse_limit,
                   r.rough, r.friction, r.tc, st.orientation is not None)

    def _export(self) -> None:
        st = self.state
        export(self._now, self.kin, st.position, st.velocity, st.spin, st.clock, self.quat,
               st.orientation is not None)

    def _check_status(self, status: int, sphere: int) -> None:
        if status == STATUS_COLLAPSE:
            raise CollapseError(
                f"inelastic collapse at t = {self.time:.6g}: sphere {sphere} "
                f"collided more than {self.collapse_limit} times within {self.collapse_window:g} "
                f"initial mean free times; switch on the TC model ([collision] tc = ...) to go on")

    # ------------------------------------------------------------------ interface
    @property
    def energy_lost(self) -> float:
        return self._energy_lost

    def advance(self, until_time: float = math.inf, until_collisions: float = math.inf) -> None:
        st = self.state
        collision_stop = int(min(until_collisions, 2**62))
        t_stop = (until_time - self._epoch) / st.velocity_scale
        while True:
            out = self._run(t_stop=t_stop, collision_stop=collision_stop, max_events=self.events_per_call)
            self.collisions, self._now, next_event = int(out[0]), float(out[1]), float(out[2])
            self._energy_lost = float(out[5])
            self._check_status(int(out[3]), int(out[4]))
            if self.collisions >= collision_stop:
                break
            if next_event > t_stop:
                if math.isfinite(t_stop):
                    self._now = t_stop
                break
        self._write_box()
        self._export()
        if self.needs_rescale():
            self._rescale()

    def _rescale(self) -> None:
        """Rescale (see Engine._begin_rescale) and re-predict every sphere."""
        factor, drift = self._begin_rescale()
        self.window_start.fill(-INF)
        scale_velocities(factor, drift, self.kin, self.state.spin)
        self._write_box()
        self._export()
        self._predict_all()

    def counters(self) -> dict:
        c = self.counter_array.to_numpy()
        return {"events": int(c[C_EVENTS]), "collisions": int(c[C_COLLISIONS]),
                "cell_crossings": int(c[C_CROSSINGS]), "stale_events": int(c[C_STALE]),
                "velocity_scale": self.state.velocity_scale}

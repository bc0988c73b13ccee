"""The exact engine: serial event-driven MD, compiled into Taichi kernels (docs/design.md).

One scheduled event per particle (Smallenburg-style): the earlier of its next cell crossing
and its earliest predicted collision, kept in a tournament tree of eight children per node
(tournament.py, the wide tree) so the next event is the root. Collision counters discard stale events: the
collision stored for i with partner j is valid only while j's counter equals the value
seen at prediction. Particle states are delayed (each carries its own clock).

Memory layout, chosen by measurement (a prediction is bound by cache misses, one per record
touched; docs/performance.md): each sphere's data sit in two records of one cache line each,
``kin`` (position, velocity, clock, and one ``link`` slot holding bit for bit the next sphere
of its cell list and its own collision counter) and ``ev`` (predicted collision and crossing,
cell coordinates with the crossing direction, collision partner with the partner's counter
seen, spin, start of the collapse window). A cell walk thus reads one record per candidate,
counter included, and an event reads two per sphere. The cells are singly linked lists (a
cell holds a sphere or two, so unlinking walks from the head). A scan gathers the heads of
its cells first, without branches, and walks only the non-empty ones.

Memory order: the records sit in *slots*, not in the state's order. Every ``sort_every``
collisions per particle (and at the start) the slots are renumbered cell by cell
(:func:`cell_order`), so that spheres close in space sit close in memory, and everything
indexed by slot follows: records, partners, the collapse and TC windows, orientations, the
cell lists and the tree. ``slot_sphere`` maps a slot to its sphere in the state, which keeps
its own order. A renumbering changes no event: the collision sequence is the same bit for bit
as without it (tests/test_edmd_order.py). Large arrays ask for huge pages (memory.py).

Observation: an energy-log reading needs only velocities and spins, which the records hold, so
the engine reads them there (:func:`record_sums`, once per collision count) without moving any
sphere; ``synchronise`` brings every sphere to the engine's time and copies it into the shared
:class:`State` (``export``) only when an observer needs positions.

Read top to bottom in the order things happen: free flight, cells, prediction, the kernels
(the event loop, then the renumbering). All of it is f64. Kernels take arrays as arguments,
so they compile once per rule (``RuleFlags``) and serve every box size.
"""

import math

import numpy as np
import taichi as ti

from ..collision import resolve, tc_elastic
from ..motion import contact_time, turn_quaternion
from ..state import vec3, vec4
from . import tournament
from .base import CollapseError, Engine, moment_sums
from .cells import wrap
from .memory import advise_huge_pages
from .. import theory

vec8 = ti.types.vector(8, ti.f64)
vec24 = ti.types.vector(24, ti.f64)
vec5 = ti.types.vector(5, ti.f64)
vec6 = ti.types.vector(6, ti.f64)
i64m = ti.types.ndarray(dtype=ti.i64, ndim=2)
i32a = ti.types.ndarray(dtype=ti.i32, ndim=1)
f64a = ti.types.ndarray(dtype=ti.f64, ndim=1)
i64a = ti.types.ndarray(dtype=ti.i64, ndim=1)
vec3a = ti.types.ndarray(dtype=vec3, ndim=1)
vec4a = ti.types.ndarray(dtype=vec4, ndim=1)
vec8a = ti.types.ndarray(dtype=vec8, ndim=1)

INF = math.inf
NONE = -1  # end of a cell list / no partner

# Slots of the per-sphere records kin and ev (both f64; bit-cast slots noted where defined).
K_CLOCK, K_LINK = 6, 7
E_COLLISION, E_CROSSING, E_CELL, E_PARTNER, E_SPIN, E_WINDOW = 0, 1, 2, 3, 4, 7
# Indices into the small arrays ``box`` (f64) and ``counters`` (i64).
B_L, B_CELL, B_E, B_BETA, B_MU, B_K, B_TC, B_EPOCH, B_SCALE, B_WINDOW = range(10)
C_COLLISIONS, C_CROSSINGS, C_STALE, C_STATUS, C_STATUS_INFO, C_EVENTS, C_RECORDED = range(7)
STATUS_OK, STATUS_COLLAPSE = 0, 1
# What run_events returns (one vector instead of read-backs of the counter array).
R_COLLISIONS, R_NOW, R_NEXT, R_STATUS, R_STATUS_INFO, R_LOST, R_EVENTS, R_CROSSINGS, R_STALE = range(9)
R_TAKEN, R_RESCALE, R_SUMS = 9, 10, 11  # readings taken, stopped for a rescale, six kinetic sums
OBSERVE_MAX = 256  # observation times handed to one call of run_events
SUM_BLOCK = 4096  # spheres per partial sum of record_sums (summed in parallel)


# --------------------------------------------------------------------------- free flight
# kin[i] = (x, y, z, vx, vy, vz, clock, link): r_i(t) = r + v (t - clock).
@ti.func
def r_of(k):
    return ti.Vector([k[0], k[1], k[2]])


@ti.func
def v_of(k):
    return ti.Vector([k[3], k[4], k[5]])


@ti.func
def pair_bits(lo, hi):
    """Two i32 as one f64 slot, bit for bit (``lo`` in the low 32 bits)."""
    bits = (ti.cast(hi, ti.i64) << 32) | ti.cast(ti.cast(lo, ti.u32), ti.i64)
    return ti.bit_cast(bits, ti.f64)


@ti.func
def low_of(x):
    return ti.cast((ti.bit_cast(x, ti.i64) << 32) >> 32, ti.i32)


@ti.func
def high_of(x):
    return ti.cast(ti.bit_cast(x, ti.i64) >> 32, ti.i32)


@ti.func
def link(nxt, count):
    """The last slot of kin: the next sphere of the cell list (low half) and the sphere's
    collision counter (high half). A prediction that walks a cell thus reads each
    candidate's counter from the record it loads anyway."""
    return pair_bits(nxt, count)


@ti.func
def next_of(k):
    return low_of(k[K_LINK])


@ti.func
def count_of(k):
    return high_of(k[K_LINK])


@ti.func
def w_of(ev):
    return ti.Vector([ev[E_SPIN], ev[E_SPIN + 1], ev[E_SPIN + 2]])


@ti.func
def moved(k, t):
    """Record k brought to internal time t."""
    dt = t - k[K_CLOCK]
    for a in ti.static(range(3)):
        k[a] += k[3 + a] * dt
    k[K_CLOCK] = t
    return k


@ti.func
def bring_to(i, t, kin: vec8a, w, quat: vec4a, orientation: ti.template()):
    """Advance sphere i (spin w) to internal time t in ``kin`` (w is constant in flight);
    returns its record."""
    k = kin[i]
    if ti.static(orientation):
        quat[i] = turn_quaternion(quat[i], w, t - k[K_CLOCK])
    k = moved(k, t)
    kin[i] = k
    return k


# --------------------------------------------------------------------------- cells
# Cells of edge L/ncell >= 1 (the diameter), as singly linked lists through kin[i][K_LINK];
# flat index x + ncell (y + ncell z). ev[i][E_CELL] holds bit for bit the cell's coordinates
# (16 bits each, x lowest) and the crossing direction (bits 48 and up).
@ti.func
def cell_bits(g, d):
    bits = (ti.cast(g[0], ti.i64) | (ti.cast(g[1], ti.i64) << 16) | (ti.cast(g[2], ti.i64) << 32)
            | (ti.cast(d, ti.i64) << 48))
    return ti.bit_cast(bits, ti.f64)


@ti.func
def cell_of(ev):
    bits = ti.bit_cast(ev[E_CELL], ti.i64)
    return ti.Vector([ti.cast(bits & 0xFFFF, ti.i32), ti.cast((bits >> 16) & 0xFFFF, ti.i32),
                      ti.cast((bits >> 32) & 0xFFFF, ti.i32)])


@ti.func
def direction_of(ev):
    return ti.cast(ti.bit_cast(ev[E_CELL], ti.i64) >> 48, ti.i32)


@ti.func
def flat(g, ncell):
    return g[0] + ncell * (g[1] + ncell * g[2])


@ti.func
def cell_remove(i, c, after, kin: vec8a, head: i32a):
    """Unlink i, followed by ``after``, from the list of cell c, walking from the head: cells
    hold a sphere or two, and i is usually the head, so this touches fewer records than a
    doubly linked list."""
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
def scan_cells(i, ri, vi, t, g, lo, hi, kin: vec8a, head: i32a, ncell, L, best_time, best_partner,
               best_seen):
    """Earliest collision of i (at ri with vi at t, in cell g) with the spheres in cells
    lo..hi around g.

    Two passes, chosen by measurement: first the heads of the cells are gathered without
    branches into a short local list of the non-empty ones (their loads overlap, and most
    cells are empty), then only those lists are walked.
    """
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
def predict(i, ki, ev, t, full, kin: vec8a, head: i32a, ncell, size, L):
    """Sphere i's record ``ev`` with a new crossing and collision prediction at t; ``ki`` is
    its kin record at t and ev its (new) cell.

    ``full`` scans all 27 cells; otherwise i just crossed in the direction stored in ev and
    only the 9 newly adjacent cells are scanned, the stored collision kept if its partner's
    counter is unchanged.
    """
    lo = ti.Vector([-1, -1, -1])
    hi = ti.Vector([1, 1, 1])
    best_time = INF
    best_partner = NONE
    best_seen = 0
    if not full:
        p, seen = low_of(ev[E_PARTNER]), high_of(ev[E_PARTNER])
        if p != NONE and count_of(kin[p]) == seen:
            best_time, best_partner, best_seen = ev[E_COLLISION], p, seen
            d = direction_of(ev)
            side = 1 if d % 2 == 1 else -1
            for a in ti.static(range(3)):
                if a == d // 2:
                    lo[a] = side
                    hi[a] = side
    g = cell_of(ev)
    ri, vi = r_of(ki), v_of(ki)
    best_time, best_partner, best_seen = scan_cells(i, ri, vi, t, g, lo, hi, kin, head, ncell, L,
                                                    best_time, best_partner, best_seen)
    ct, cd = crossing(ri, vi, t, g, size)
    ev[E_COLLISION] = best_time
    ev[E_CROSSING] = ct
    ev[E_CELL] = cell_bits(g, cd)
    ev[E_PARTNER] = pair_bits(best_partner, best_seen)
    return ev


@ti.func
def event_time(ev):
    """A sphere's next event: the earlier of its collision and its crossing."""
    return ti.min(ev[E_COLLISION], ev[E_CROSSING])


# --------------------------------------------------------------------------- kernels
@ti.kernel
def load(pos: vec3a, vel: vec3a, spin: vec3a, orientation_in: vec4a, kin: vec8a, ev: vec8a,
         quat: vec4a, slot_sphere: i32a, head: i32a, box: f64a, orientation: ti.template()):
    """Pack the State into ``kin`` and ``ev`` at internal time 0 (slot i holds sphere i),
    positions wrapped into [0, L), and put every sphere in its cell (serially, so the lists are
    the same in every run)."""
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
        v, w = vel[i], spin[i]
        g = ti.min(ti.cast(ti.floor(x / size), ti.i32), ncell - 1)
        c = flat(g, ncell)
        kin[i] = ti.Vector([x[0], x[1], x[2], v[0], v[1], v[2], 0.0, link(head[c], 0)], dt=ti.f64)
        head[c] = i
        ev[i] = ti.Vector([INF, INF, cell_bits(g, 0), pair_bits(NONE, 0), w[0], w[1], w[2], -INF],
                          dt=ti.f64)
        slot_sphere[i] = i
        if ti.static(orientation):
            quat[i] = orientation_in[i]


@ti.kernel
def export(t: ti.f64, kin: vec8a, ev: vec8a, quat: vec4a, slot_sphere: i32a, pos: vec3a, vel: vec3a,
           spin: vec3a, clock: f64a, orientation_out: vec4a, orientation: ti.template()):
    """Bring every sphere to internal time t (no event lies before t) and copy it to its place
    in the State."""
    for s in kin:
        w = w_of(ev[s])
        k = bring_to(s, t, kin, w, quat, orientation)
        i = slot_sphere[s]
        pos[i] = r_of(k)
        vel[i] = v_of(k)
        spin[i] = w
        clock[i] = t
        if ti.static(orientation):
            orientation_out[i] = quat[s]


# --------------------------------------------------------------------------- kinetic sums
# [sum v^2, sum w^2, sum v_x, sum v_y, sum v_z, non-finite count] from the records, as
# base._kinetic_sums from the state, but exact and independent of the order of the slots: each
# term x of quantity q is cut into integers on two fixed grids, h = trunc(x scale[q]) and
# l = trunc((x scale[q] - h) fine) (both cuts exact in floating point), and the integers are
# summed. Integer sums do not depend on their order, so neither the renumbering of the slots nor
# the split into blocks summed in parallel changes a bit. ``scale[q]`` (a power of two, below
# 2^61 / the largest possible sum of |x|) keeps the sums in range, ``fine`` (a power of two,
# 2^62 / N or less) the second grid's; a term is resolved to 2^-(k + m) for scale = 2^k,
# fine = 2^m, far below its own rounding (EventDrivenEngine._bound_sums). With a non-finite
# term the sums are NaN (and the term is counted).
@ti.func
def add_terms(acc, k, e, scale, fine):
    """``acc`` (11 integers: h of the five quantities, l of the five, non-finite count) with the
    terms of one sphere (records k, e) added."""
    v, w = v_of(k), w_of(e)
    x = ti.Vector([v.dot(v), w.dot(w), v[0], v[1], v[2]], dt=ti.f64)
    check = x[0] + x[1]
    if ti.math.isnan(check) or ti.math.isinf(check):
        acc[10] += 1
    else:
        for q in ti.static(range(5)):
            y = x[q] * scale[q]
            h = ti.cast(y, ti.i64)
            acc[q] += h
            acc[5 + q] += ti.cast((y - ti.cast(h, ti.f64)) * fine, ti.i64)
    return acc


@ti.func
def sums_of(acc, scale, fine):
    """The six kinetic sums of the integers ``acc``."""
    out = ti.Vector.zero(ti.f64, 6)
    for q in ti.static(range(5)):
        out[q] = (ti.cast(acc[q], ti.f64) + ti.cast(acc[5 + q], ti.f64) / fine) / scale[q]
        if acc[10] > 0:
            out[q] = ti.math.nan
    out[5] = ti.cast(acc[10], ti.f64)
    return out


@ti.kernel
def record_sums(kin: vec8a, ev: vec8a, partial: i64m, scale: vec5, fine: ti.f64) -> vec6:
    """The kinetic sums (see above), blocks of SUM_BLOCK slots in parallel."""
    n = kin.shape[0]
    for b in range(partial.shape[0]):
        acc = ti.Vector.zero(ti.i64, 11)
        for s in range(b * SUM_BLOCK, ti.min(n, (b + 1) * SUM_BLOCK)):
            acc = add_terms(acc, kin[s], ev[s], scale, fine)
        for q in ti.static(range(11)):
            partial[b, q] = acc[q]
    total = ti.Vector.zero(ti.i64, 11)
    ti.loop_config(serialize=True)
    for b in range(partial.shape[0]):
        for q in ti.static(range(11)):
            total[q] += partial[b, q]
    return sums_of(total, scale, fine)


@ti.kernel
def predict_all(kin: vec8a, ev: vec8a, head: i32a, box: f64a, t: ti.f64):
    """Predict every sphere at internal time t (in parallel; all clocks equal t)."""
    L = box[B_L]
    size = box[B_CELL]
    ncell = ti.cast(ti.round(L / size), ti.i32)
    for i in kin:
        ev[i] = predict(i, kin[i], ev[i], t, True, kin, head, ncell, size, L)


@ti.kernel
def build_tree(ev: vec8a, tree_time: f64a, tree_id: i32a, offsets: i32a, levels: ti.i32):
    """The tree from the records' event times: the leaves in parallel, then level by level."""
    n = ev.shape[0]
    for s in range(offsets[1]):
        tree_time[s] = INF
        if s < n:
            tree_time[s] = event_time(ev[s])
    ti.loop_config(serialize=True)
    for _ in range(1):
        for level in range(levels - 1):
            for g in range((offsets[level + 1] - offsets[level]) // tournament.WIDTH):
                tournament.wide_play(level, g, tree_time, tree_id, offsets)


@ti.kernel
def run_events(kin: vec8a, ev: vec8a, quat: vec4a, head: i32a, tree_time: f64a, tree_id: i32a, tree_offsets: i32a,
               last_collision: f64a, window_count: i32a,
               box: f64a, counters: i64a, energy_lost: f64a, slot_sphere: i32a, record: vec4a,
               observe: f64a, readings: vec8a, grid: vec5, fine: ti.f64,
               levels: ti.i32, t_now: ti.f64, t_stop: ti.f64, collision_stop: ti.i64,
               max_events: ti.i32, collapse_limit: ti.i32, n_observe: ti.i32, rescale_below: ti.f64,
               rough: ti.template(), friction: ti.template(), tc: ti.template(),
               orientation: ti.template(), recording: ti.template()) -> vec24:
    """Process events in time order, serially, from internal time ``t_now`` until the next one
    lies after ``t_stop``, ``collision_stop`` collisions are done, ``max_events`` are processed,
    or a collapse.

    On the way, a reading at each of the first ``n_observe`` internal times ``observe`` (in
    order, before ``t_stop``) once every event up to it is processed: the kinetic sums, the
    collisions and the loss into ``readings`` (unless the collision stop came first). A reading
    whose sum v^2 is below ``rescale_below`` ends the call (the host rescales). The kinetic
    sums at the end are returned (``grid``, ``fine``: see record_sums).

    ``energy_lost[0]`` accumulates the physical loss (internal loss / velocity_scale^2). With
    ``recording``, the first ``record.shape[0]`` collisions go into ``record`` as (physical
    time, lower sphere, higher sphere, 0), spheres numbered as in the State.
    Returns the R_* entries: reading small arrays back costs about a millisecond each, a return
    value does not.

    The counters, the clock and the loss live in locals during the loop (one serial task,
    hence the outer loop of one pass) and go back to their arrays at the end: a store to any
    array makes the compiled code reload every array's address, and ``+=`` on a global is
    an atomic. For the same reason each event loads a sphere's records once and stores each
    once, whole (component stores into vector array elements, ``kin[i][a] = x``, gave wrong
    results in this kernel with Taichi 1.7.4).
    """
    out = ti.Vector.zero(ti.f64, 24)
    ti.loop_config(serialize=True)
    for _ in range(1):
        L = box[B_L]
        size = box[B_CELL]
        ncell = ti.cast(ti.round(L / size), ti.i32)
        e, beta, mu, k, t_c = box[B_E], box[B_BETA], box[B_MU], box[B_K], box[B_TC]
        epoch, scale, window = box[B_EPOCH], box[B_SCALE], box[B_WINDOW]
        inv_scale2 = 1.0 / (scale * scale)
        collisions, crossings = counters[C_COLLISIONS], counters[C_CROSSINGS]
        stale, events = counters[C_STALE], counters[C_EVENTS]
        status, status_info = counters[C_STATUS], counters[C_STATUS_INFO]
        recorded = counters[C_RECORDED]
        now, lost = t_now, energy_lost[0]
        n = kin.shape[0]
        taken = 0
        rescale = 0
        root = tree_offsets[levels - 1]
        for _event in range(max_events):
            i = tree_id[root - tree_offsets[1]]
            t = tree_time[root]
            if collisions >= collision_stop or status != STATUS_OK:
                break
            while taken < n_observe and observe[taken] < ti.min(t, INF):  # every event before it is done
                acc = ti.Vector.zero(ti.i64, 11)
                for s in range(n):
                    acc = add_terms(acc, kin[s], ev[s], grid, fine)
                sums = sums_of(acc, grid, fine)
                readings[taken] = ti.Vector([sums[0], sums[1], sums[2], sums[3], sums[4], sums[5],
                                             ti.cast(collisions, ti.f64), lost], dt=ti.f64)
                now = observe[taken]
                taken += 1
                if sums[0] < rescale_below:
                    rescale = 1
                    break
            if rescale == 1 or t > t_stop or t == INF:
                break
            now = t
            events += 1
            ei = ev[i]
            if ei[E_CROSSING] <= ei[E_COLLISION]:
                # cell crossing: move to the neighbour cell, snapping to the face exactly
                ki = kin[i]
                if ti.static(orientation):
                    quat[i] = turn_quaternion(quat[i], w_of(ei), t - ki[K_CLOCK])
                ki = moved(ki, t)
                d = direction_of(ei)
                g0 = cell_of(ei)
                g = g0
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
                        ki[a] = x
                cell_remove(i, flat(g0, ncell), next_of(ki), kin, head)
                c = flat(g, ncell)
                ki[K_LINK] = link(head[c], count_of(ki))
                kin[i] = ki
                head[c] = i
                ei[E_CELL] = cell_bits(g, d)
                crossings += 1
                ei = predict(i, ki, ei, t, False, kin, head, ncell, size, L)
                ev[i] = ei
                tournament.wide_update(i, event_time(ei), tree_time, tree_id, tree_offsets, levels)
            else:
                j = low_of(ei[E_PARTNER])
                if count_of(kin[j]) != high_of(ei[E_PARTNER]):
                    stale += 1
                    ki = bring_to(i, t, kin, w_of(ei), quat, orientation)
                    ei = predict(i, ki, ei, t, True, kin, head, ncell, size, L)
                    ev[i] = ei
                    tournament.wide_update(i, event_time(ei), tree_time, tree_id, tree_offsets, levels)
                else:
                    ej = ev[j]
                    ki = bring_to(i, t, kin, w_of(ei), quat, orientation)
                    kj = bring_to(j, t, kin, w_of(ej), quat, orientation)
                    dr = r_of(kj) - r_of(ki)
                    dr -= L * ti.round(dr / L)
                    nrm = dr / dr.norm()
                    t_phys = epoch + scale * t
                    elastic = False
                    if ti.static(tc):
                        elastic = tc_elastic(t_phys, last_collision[i], last_collision[j], t_c)
                        last_collision[i] = t_phys
                        last_collision[j] = t_phys
                    if ti.static(recording):
                        if recorded < record.shape[0]:
                            a, b = slot_sphere[i], slot_sphere[j]
                            record[recorded] = ti.Vector([t_phys, ti.min(a, b), ti.max(a, b), 0.0], dt=ti.f64)
                            recorded += 1
                    dv, dw, de = resolve(nrm, v_of(ki), v_of(kj), w_of(ei), w_of(ej), e, beta, mu, k,
                                         elastic, rough, friction)
                    for a in ti.static(range(3)):
                        ki[3 + a] += dv[a]
                        kj[3 + a] -= dv[a]
                        if ti.static(rough):
                            ei[E_SPIN + a] += dw[a]
                            ej[E_SPIN + a] += dw[a]
                    ki[K_LINK] = link(next_of(ki), count_of(ki) + 1)
                    kj[K_LINK] = link(next_of(kj), count_of(kj) + 1)
                    kin[i] = ki
                    kin[j] = kj
                    lost = lost + de * inv_scale2
                    collisions += 1
                    # collapse watch: too many collisions of one sphere inside a short window
                    for p in ti.static(range(2)):
                        q = i if p == 0 else j
                        eq = ei if p == 0 else ej
                        count = window_count[q] + 1
                        if t - eq[E_WINDOW] > window:
                            eq[E_WINDOW] = t
                            count = 1
                        window_count[q] = count
                        if count > collapse_limit:
                            status = STATUS_COLLAPSE
                            status_info = q
                        eq = predict(q, ki if p == 0 else kj, eq, t, True, kin, head, ncell, size, L)
                        ev[q] = eq
                        tournament.wide_update(q, event_time(eq), tree_time, tree_id, tree_offsets, levels)
        if status == STATUS_COLLAPSE and status_info >= 0:
            status_info = slot_sphere[status_info]  # the sphere's number in the State
        counters[C_COLLISIONS], counters[C_CROSSINGS] = collisions, crossings
        counters[C_STALE], counters[C_EVENTS] = stale, events
        counters[C_STATUS], counters[C_STATUS_INFO] = status, status_info
        counters[C_RECORDED] = recorded
        energy_lost[0] = lost
        out[R_COLLISIONS], out[R_NOW], out[R_NEXT] = ti.cast(collisions, ti.f64), now, tree_time[root]
        out[R_STATUS], out[R_STATUS_INFO] = ti.cast(status, ti.f64), ti.cast(status_info, ti.f64)
        out[R_LOST], out[R_EVENTS] = lost, ti.cast(events, ti.f64)
        out[R_CROSSINGS], out[R_STALE] = ti.cast(crossings, ti.f64), ti.cast(stale, ti.f64)
        out[R_TAKEN], out[R_RESCALE] = ti.cast(taken, ti.f64), ti.cast(rescale, ti.f64)
        acc = ti.Vector.zero(ti.i64, 11)
        for s in range(n):
            acc = add_terms(acc, kin[s], ev[s], grid, fine)
        sums = sums_of(acc, grid, fine)
        for q in ti.static(range(6)):
            out[R_SUMS + q] = sums[q]
    return out


@ti.kernel
def scale_velocities(factor: ti.f64, drift: vec3, kin: vec8a, ev: vec8a):
    """v <- (v - drift) factor and w <- w factor; clocks restart at 0 (all equal before), and
    so do the collapse windows. ``drift`` is the mean velocity, zero but for round-off (see
    Engine._begin_rescale)."""
    for i in kin:
        k = kin[i]
        e = ev[i]
        for a in ti.static(range(3)):
            k[3 + a] = (k[3 + a] - drift[a]) * factor
            e[E_SPIN + a] = e[E_SPIN + a] * factor
        k[K_CLOCK] = 0.0
        e[E_WINDOW] = -INF
        kin[i] = k
        ev[i] = e


# --------------------------------------------------------------------------- memory order
@ti.kernel
def cell_order(kin: vec8a, head: i32a, perm_from: i32a, perm_to: i32a):
    """The slots renumbered cell by cell, cells in flat order (x fastest), each cell's list in
    its order: new slot s takes old slot ``perm_from[s]``; old slot o goes to ``perm_to[o]``."""
    ti.loop_config(serialize=True)
    for _ in range(1):
        s = 0
        for c in range(head.shape[0]):
            o = head[c]
            while o != NONE:
                perm_from[s] = o
                perm_to[o] = s
                s += 1
                o = next_of(kin[o])


@ti.kernel
def gather_records(source: vec8a, target: vec8a, perm_from: i32a, perm_to: i32a,
                   partner: ti.template()):
    """target[s] = source[perm_from[s]]; with ``partner``, the partner slot (ev) renumbered."""
    for s in target:
        r = source[perm_from[s]]
        if ti.static(partner):
            p = low_of(r[E_PARTNER])
            if p != NONE:
                r[E_PARTNER] = pair_bits(perm_to[p], high_of(r[E_PARTNER]))
        target[s] = r


@ti.kernel
def gather_small(perm_from: i32a, window_count: i32a, slot_sphere: i32a, last_collision: f64a,
                 quat: vec4a, packed: vec8a, tc: ti.template(), orientation: ti.template()):
    """The small per-slot arrays in the new order, packed into one record per slot (i32 values
    are exact in f64)."""
    for s in packed:
        o = perm_from[s]
        r = ti.Vector.zero(ti.f64, 8)
        r[0] = ti.cast(window_count[o], ti.f64)
        r[1] = ti.cast(slot_sphere[o], ti.f64)
        if ti.static(tc):
            r[2] = last_collision[o]
        if ti.static(orientation):
            q = quat[o]
            for a in ti.static(range(4)):
                r[3 + a] = q[a]
        packed[s] = r


@ti.kernel
def unpack_small(packed: vec8a, window_count: i32a, slot_sphere: i32a, last_collision: f64a,
                 quat: vec4a, tc: ti.template(), orientation: ti.template()):
    for s in packed:
        r = packed[s]
        window_count[s] = ti.cast(r[0], ti.i32)
        slot_sphere[s] = ti.cast(r[1], ti.i32)
        if ti.static(tc):
            last_collision[s] = r[2]
        if ti.static(orientation):
            quat[s] = ti.Vector([r[3], r[4], r[5], r[6]], dt=ti.f64)


@ti.kernel
def relink(kin: vec8a, ev: vec8a, head: i32a, box: f64a):
    """The cell lists built again from the records' cells, each list in slot order (serially,
    from the last slot, so that after cell_order the heads are written in streaming order)."""
    L = box[B_L]
    size = box[B_CELL]
    ncell = ti.cast(ti.round(L / size), ti.i32)
    for c in head:
        head[c] = NONE
    ti.loop_config(serialize=True)
    for q in range(kin.shape[0]):
        s = kin.shape[0] - 1 - q
        c = flat(cell_of(ev[s]), ncell)
        k = kin[s]
        k[K_LINK] = link(head[c], count_of(k))
        kin[s] = k
        head[c] = s


class EventDrivenEngine(Engine):
    """Exact serial EDMD (see the module docstring).

    ``events_per_call`` bounds one kernel call; ``collapse_limit`` collisions of one sphere
    within ``collapse_window`` initial mean free times is taken for inelastic collapse.
    ``min_cell`` is the smallest cell edge (default: about 0.17 spheres per cell, at least 1).
    ``sort_every``: collisions per particle between renumberings of the slots in cell order
    (None: never, not even at the start). ``record_collisions``: keep the first that many
    collisions (:meth:`collision_record`).
    """

    name = "edmd"
    checkpoint_skip = Engine.checkpoint_skip + ("scratch", "perm_from", "perm_to", "partial_sums",
                                                "observe_times", "readings")

    def __init__(self, *args, events_per_call: int = 4_000_000, collapse_limit: int = 10_000,
                 collapse_window: float = 1e-3, min_cell: float | None = None,
                 sort_every: float | None = 4.0, record_collisions: int = 0, **kwargs):
        super().__init__(*args, **kwargs)
        st = self.state
        n, L = st.n, st.box_length
        if min_cell is None:  # measured: fastest near 0.17 spheres per cell, never below a diameter
            min_cell = max(1.0, (0.17 * L ** 3 / n) ** (1.0 / 3.0))
        self.ncell = max(min(4, int(math.floor(L))), int(math.floor(L / min_cell)))
        if self.ncell < 4:
            raise ValueError(f"box edge {L:.3g} below 4 diameters: too few cells")
        if self.ncell >= 1 << 16:
            raise ValueError(f"{self.ncell} cells a side: at most 65535 fit a cell record")
        self.cell_size = L / self.ncell
        offsets = tournament.wide_offsets(n)
        self.tree_levels = len(offsets) - 1
        self.events_per_call = events_per_call
        self.collapse_limit = collapse_limit
        self.collapse_window = collapse_window
        self.sort_every = sort_every
        phi = n * math.pi / (6 * L ** 3)
        self._window = collapse_window * theory.mean_free_time(phi, self.reference_temperature)
        self._orientation = st.orientation is not None

        def arr(dtype, size, value):
            a = ti.ndarray(dtype, shape=size)
            a.fill(value)
            return a

        self.kin = ti.Vector.ndarray(8, ti.f64, shape=n)
        self.ev = ti.Vector.ndarray(8, ti.f64, shape=n)
        self.scratch = ti.Vector.ndarray(8, ti.f64, shape=n)  # the renumbering's second buffer
        self.slot_sphere = arr(ti.i32, n, 0)
        self.perm_from = arr(ti.i32, n, 0)
        self.perm_to = arr(ti.i32, n, 0)
        self.head = arr(ti.i32, self.ncell ** 3, NONE)
        self.tree_time = arr(ti.f64, offsets[-1], INF)
        self.tree_id = arr(ti.i32, offsets[-1] - offsets[1], 0)
        self.tree_offsets = arr(ti.i32, len(offsets), 0)
        self.tree_offsets.from_numpy(np.array(offsets, dtype=np.int32))
        self.last_collision = arr(ti.f64, n if self.rule.tc else 1, -INF)  # physical time
        self.window_count = arr(ti.i32, n, 0)
        self.counter_array = arr(ti.i64, 7, 0)
        self.energy_lost_array = arr(ti.f64, 1, 0.0)
        self.partial_sums = ti.ndarray(ti.i64, shape=((n + SUM_BLOCK - 1) // SUM_BLOCK, 11))
        self.quat = ti.Vector.ndarray(4, ti.f64, shape=n if self._orientation else 1)
        self.record = ti.Vector.ndarray(4, ti.f64, shape=max(1, record_collisions))
        self.observe_times = arr(ti.f64, OBSERVE_MAX, INF)
        self.readings = ti.Vector.ndarray(8, ti.f64, shape=OBSERVE_MAX)
        self._recording = record_collisions > 0
        self.box = ti.ndarray(ti.f64, shape=10)
        advise_huge_pages(self.kin, self.ev, self.scratch, self.head, self.tree_time, self.tree_id,
                          self.window_count, self.slot_sphere, self.last_collision, self.quat)
        self._energy_lost = 0.0
        self._counts = {"events": 0, "cell_crossings": 0, "stale_events": 0}
        self.sorts = 0
        self._sums: list[float] = []
        self._sums_at = -1  # the collision count of _sums (-1: none)
        start = moment_sums(st.velocity, st.spin, central=False)  # the state's (records not loaded)
        self._bound_sums(start[0] + st.inertia_factor / 4.0 * start[1])
        self._write_box()
        quat_in = st.orientation if self._orientation else self.quat
        load(st.position, st.velocity, st.spin, quat_in, self.kin, self.ev, self.quat, self.slot_sphere,
             self.head, self.box, self._orientation)
        self._next_sort = math.inf
        if sort_every is not None:
            self._renumber()
            self._next_sort = max(1, round(sort_every * n / 2))
        self._predict_all()
        self._run(t_stop=0.0, collision_stop=0, max_events=0)  # compile now, outside timings
        self._export()
        self._synced = True  # the state holds every sphere at the engine's time

    # ------------------------------------------------------------------ helpers
    def _write_box(self) -> None:
        st = self.state
        values = [st.box_length, self.cell_size, self.normal_restitution, self.tangential_restitution,
                  self.friction, st.inertia_factor, self.tc, self._epoch, st.velocity_scale, self._window]
        self.box.from_numpy(np.array(values, dtype=np.float64))

    def _predict_all(self) -> None:
        predict_all(self.kin, self.ev, self.head, self.box, self._now)
        build_tree(self.ev, self.tree_time, self.tree_id, self.tree_offsets, self.tree_levels)

    def _run(self, t_stop: float, collision_stop: int, max_events: int, observe=(),
             rescale_below: float = -1.0) -> np.ndarray:
        """One call of run_events, readings at the internal times ``observe`` on the way; the
        engine's clocks, counters and kinetic sums updated from what it returns."""
        r = self.rule
        if len(observe):
            self.observe_times.from_numpy(np.concatenate([observe, np.full(OBSERVE_MAX - len(observe), INF)]))
        out = run_events(self.kin, self.ev, self.quat, self.head, self.tree_time, self.tree_id, self.tree_offsets,
                         self.last_collision, self.window_count, self.box, self.counter_array,
                         self.energy_lost_array, self.slot_sphere, self.record, self.observe_times, self.readings,
                         ti.Vector(self._sum_scales, dt=ti.f64), self._sum_fine, self.tree_levels, self._now,
                         t_stop, collision_stop, max_events, self.collapse_limit, len(observe), rescale_below,
                         r.rough, r.friction, r.tc, self._orientation, self._recording)
        self.collisions, self._now = int(out[R_COLLISIONS]), float(out[R_NOW])
        self._energy_lost = float(out[R_LOST])
        self._counts = {"events": int(out[R_EVENTS]), "cell_crossings": int(out[R_CROSSINGS]),
                        "stale_events": int(out[R_STALE])}
        self._sums = [float(x) for x in out[R_SUMS:R_SUMS + 6]]
        self._sums_at = self.collisions
        self._synced = False
        return out

    def _export(self) -> None:
        st = self.state
        export(self._now, self.kin, self.ev, self.quat, self.slot_sphere, st.position, st.velocity,
               st.spin, st.clock, st.orientation if self._orientation else self.quat, self._orientation)

    def _renumber(self) -> None:
        """Renumber the slots cell by cell (see the module docstring); changes no event."""
        cell_order(self.kin, self.head, self.perm_from, self.perm_to)
        gather_records(self.kin, self.scratch, self.perm_from, self.perm_to, False)
        self.kin, self.scratch = self.scratch, self.kin
        gather_records(self.ev, self.scratch, self.perm_from, self.perm_to, True)
        self.ev, self.scratch = self.scratch, self.ev
        tc, orientation = self.rule.tc, self._orientation
        gather_small(self.perm_from, self.window_count, self.slot_sphere, self.last_collision, self.quat,
                     self.scratch, tc, orientation)
        unpack_small(self.scratch, self.window_count, self.slot_sphere, self.last_collision, self.quat,
                     tc, orientation)
        relink(self.kin, self.ev, self.head, self.box)
        build_tree(self.ev, self.tree_time, self.tree_id, self.tree_offsets, self.tree_levels)
        self.sorts += 1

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

    def _moment_arrays(self):
        """The velocities and spins read from the records (no synchronisation needed)."""
        if "kin" not in self.__dict__:  # while the engine is being made
            return super()._moment_arrays()
        return self.kin, self.ev, 3, E_SPIN, None

    def kinetic_sums(self) -> np.ndarray:
        """As Engine.kinetic_sums, read from the records (no synchronisation needed), once per
        collision count: only collisions (and rescales) change velocities and spins."""
        if "kin" not in self.__dict__:  # while the engine is being made
            return super().kinetic_sums()
        if self._sums_at != self.collisions:
            scale = ti.Vector(self._sum_scales, dt=ti.f64)
            self._sums = [float(x) for x in record_sums(self.kin, self.ev, self.partial_sums, scale,
                                                         self._sum_fine)]
            self._sums_at = self.collisions
        return np.array(self._sums)

    def _bound_sums(self, twice_energy: float) -> None:
        """The grids of record_sums for a gas whose sum v^2 + I sum w^2 (internal units) is at
        most ``twice_energy``, which collisions never raise: |sum v^2| <= E2, sum w^2 <= E2 / I,
        sum |v_a| <= sqrt(N E2); each bound doubled against round-off."""
        n, inertia = self.state.n, self.state.inertia_factor / 4.0
        e2 = 2.0 * max(twice_energy, 1e-300)
        bounds = [e2, e2 / inertia] + [math.sqrt(n * e2)] * 3
        # (a gas at rest: every term is 0, any grid will do)
        self._sum_scales = [math.ldexp(1.0, min(61 - math.frexp(b)[1], 1000)) for b in bounds]
        self._sum_fine = math.ldexp(1.0, 62 - max(1, n).bit_length())

    def synchronise(self) -> None:
        if not self._synced:
            self._export()
            self._synced = True

    def advance(self, until_time: float = math.inf, until_collisions: float = math.inf,
                observe_times=(), sync: bool = True) -> list[dict]:
        """As Engine.advance. Readings without the cumulants are taken inside the event loop
        (run_events): one pass over the records each, no stop and no call of its own. The
        cumulants (``observe_cumulants``) are moments about the means, which that one pass
        does not have, so a log with them stops the loop at each observation time instead and
        reads the records there (a return from the kernel; nothing is synchronised)."""
        times = [t for t in observe_times if t < until_time]
        readings: list[dict] = []
        if not self.observe_cumulants:
            self._advance(until_time, until_collisions, times, readings)
        else:
            for t in times:
                self._advance(t, until_collisions)
                if t > self.time * (1 + 1e-15):
                    break  # stopped by the count of collisions first
                readings.append(dict(self.observables(), time=t))  # t to round-off
            self._advance(until_time, until_collisions)
        if sync:
            self.synchronise()
        return readings

    def _advance(self, until_time: float, until_collisions: float, observe_times=(),
                 readings: list | None = None) -> None:
        st = self.state
        collision_stop = int(min(until_collisions, 2**62))
        pending = list(observe_times)
        while True:
            internal = lambda t: (t - self._epoch) / st.velocity_scale
            t_stop = internal(until_time)
            observe = np.array([internal(t) for t in pending[:OBSERVE_MAX]], dtype=np.float64)
            rescale_below = 3.0 * st.n * self.reference_temperature / self.rescale_factor
            out = self._run(t_stop, min(collision_stop, self._next_sort), self.events_per_call, observe,
                            rescale_below)
            taken = int(out[R_TAKEN])
            if taken:
                rows = self.readings.to_numpy()[:taken]
                for t, row in zip(pending, rows):
                    readings.append(self.observables_of(row[:6], t, int(row[6]), float(row[7])))
                pending = pending[taken:]
            self._check_status(int(out[R_STATUS]), int(out[R_STATUS_INFO]))
            if out[R_RESCALE]:  # at the last reading's time, every event before it done
                self._now = float(observe[taken - 1])
                self._rescale()
                continue
            if self.collisions >= self._next_sort:
                self._renumber()
                self._next_sort = self.collisions + max(1, round(self.sort_every * st.n / 2))
            if self.collisions >= collision_stop:
                break
            if float(out[R_NEXT]) > t_stop and not pending:
                if math.isfinite(t_stop):
                    self._now = max(self._now, t_stop)  # never back in time
                break
        if self.needs_rescale():
            self._rescale()

    def _rescale(self) -> None:
        """Rescale (see Engine._begin_rescale) and re-predict every sphere; the scaling needs
        every clock at the engine's time, so the spheres are synchronised first."""
        self.synchronise()
        sums = self.kinetic_sums()
        factor, drift = self._begin_rescale()
        scale_velocities(factor, drift, self.kin, self.ev)
        self._bound_sums(factor ** 2 * (sums[0] + self.state.inertia_factor / 4.0 * sums[1]))
        self._sums_at = -1
        self._write_box()
        self._export()
        self._predict_all()

    def counters(self) -> dict:
        return {"events": self._counts["events"], "collisions": self.collisions,
                "cell_crossings": self._counts["cell_crossings"], "stale_events": self._counts["stale_events"],
                "renumberings": self.sorts, "velocity_scale": self.state.velocity_scale}

    def collision_record(self) -> np.ndarray:
        """The recorded collisions (``record_collisions``) as rows (physical time, lower sphere,
        higher sphere), spheres numbered as in the State."""
        m = int(self.counter_array.to_numpy()[C_RECORDED]) if self._recording else 0
        return self.record.to_numpy()[:m, :3]

"""The parallel time-stepped engine (docs/design.md, "The exactness rule for parallel resolution").

Time is cut into steps of adaptive length (``step_fraction`` Enskog mean free times). Inside a
step every sphere keeps its own clock (delayed states, as in edmd) and its earliest candidate
collision ``(cand_t, cand_p)`` with a partner from its Verlet list. Round after round, a set of
conflict-free pairs is resolved in parallel, until no candidate lies before the step's end:

* ``exact``: pair (i, j) is resolved when p_i = j, p_j = i and t_i is no later than the candidate
  of every other sphere in the lists of i and j (the local-minimum rule). A pair found overlapping
  at its common clock (beyond round-off) betrays an out-of-order event: the step is then restored
  from its checkpoint and its two halves resolved the same way, each repaired again if need be;
  below MAX_SPLITS halvings an interval is replayed serially (an event-driven loop over the
  lists), so the result is exact. A deadlock (ties) is replayed serially at once.
* ``mutual``: pair (i, j) is resolved when each is the other's earliest candidate. Faster per
  round, approximate: every overlap found is counted (``violations``) and resolved at once.

A round is one kernel launch (play_round), and the kernels that end a phase return what the
host needs (a status, a bound, a count) instead of the host reading arrays back: a launch
(about 35 us and 12 us per array argument here) and a read-back (150 us) cost as much as a
round's work at N = 1e4, and still half of a step's time there.

Re-prediction after a round touches only the collided spheres and their neighbours: a sphere's
candidate can only be invalidated by its partner colliding, and only a collided sphere can offer
an earlier one. Candidates stay valid across steps (they are absolute times) and across list
rebuilds: a rebuild computes pair times only for the pairs new in the lists (renew_candidates).

Verlet lists (cut-off 1 + skin) are rebuilt in parallel from a cell list (counting sort by cell,
positions copied in cell order) when the two largest displacements since the last build could
add up to more than the skin before the step's end; after the step the bound is checked again
with the path actually flown (collisions can speed a sphere up), and a step that broke it is
restored and redone with fresh lists. The automatic skin covers what the two fastest spheres
close in ``list_steps`` steps (1 by default: one rebuild per step was the fastest choice at
N = 256 000, phi = 0.1 and 0.3, against 1.5 and 2; bench/stepped_bench.py).

Working copies: the engine advances its own copies of positions, velocities, spins, clocks
and orientations, published into the state when ``advance`` returns. Every ``sort_every``-th
list rebuild renumbers them in cell order (spheres near in space near in memory; 1.1x on the
lattice start, 1.3x from a scrambled order at N = 256 000), ``ident`` mapping a working slot
to the state's sphere; collisions are recorded under the state's indices.

Precision: f64 by default. ``precision = "f32"`` keeps positions, velocities, spins and
orientations in 32 bits; clocks, candidate times and the energy account stay f64, and
arithmetic inside a kernel is promoted to f64 by the f64 parameters (Taichi's default_fp), so
what it costs in accuracy is the rounding of the stored vectors. Its overlap tolerance grows
to that rounding (F32_TOL_PER_LENGTH times the box edge).

Candidate pair times are computed canonically (lower index first), both spheres brought to their
common clock, so that i and j see bit-identical times when they predict from the same state (a
time kept from another moment may differ in the last bit: the local-minimum check therefore
skips the pair's own two spheres).
"""

import math

import numpy as np
import taichi as ti

from .. import theory
from ..collision import resolve, tc_elastic
from ..motion import contact_time, turn_quaternion
from ..state import vec3
from . import tournament
from .cells import wrap
from .base import CollapseError, Engine

i32a = ti.types.ndarray(dtype=ti.i32, ndim=1)
i64a = ti.types.ndarray(dtype=ti.i64, ndim=1)
f64a = ti.types.ndarray(dtype=ti.f64, ndim=1)
# vectors of either precision (engine.precision): f64, or f32 for positions, velocities, spins
# and orientations (see SteppedEngine); stores into them are cast to ``real``
vec3a = ti.types.ndarray(ndim=1)
vec4a = ti.types.ndarray(ndim=1)

INF = math.inf
NONE = -1
MAX_SPLITS = 4  # an exact step found out of order is halved at most this often, then replayed serially
SORT_EVERY = 16  # list rebuilds between two spatial sorts of the spheres (0: never)
SKIN_MARGIN = 1.05  # the auto skin's margin over the two fastest spheres' approach
# |r|^2 - 1 below -tol at a common clock betrays an out-of-order event; tol is round-off: 1e-9 in
# f64, and in f32 (positions rounded to 32 bits) F32_TOL_PER_LENGTH times the box edge + 1
OVERLAP_TOL = 1e-9
F32_TOL_PER_LENGTH = 4e-6

# small i32 counters ``lc`` (list lengths and flags, reset per round or per step)
L_PEND, L_PAIRS, L_NEXT, L_VIOL, L_OVERFLOW, L_ROUNDS, L_LATE, L_RESOLVED = range(8)
# what a round leaves to do (the value start_step and play_round return)
GO, DONE, DEADLOCK, OVERLAP = range(4)
STATUS = {DONE: "ok", DEADLOCK: "deadlock", OVERLAP: "overlap"}
# i64 totals ``tot`` (part of the checkpoint)
T_COLL, T_REC = 0, 1
# f64 scalars ``par``
P_L, P_E, P_BETA, P_MU, P_K, P_TC, P_EPOCH, P_SCALE, P_CUT2, P_TOL = range(10)


# --------------------------------------------------------------------------- free flight
@ti.func
def bring_to(i, t, pos: vec3a, vel: vec3a, clock: f64a, path: f64a, spin: vec3a, quat: vec4a,
             orientation: ti.template(), real: ti.template()):
    """Advance sphere i's delayed state to internal time t; add the flown length to path[i]."""
    dt = t - clock[i]
    v = vel[i]
    pos[i] = ti.cast(pos[i] + v * dt, real)
    clock[i] = t
    path[i] = path[i] + v.norm() * dt
    if ti.static(orientation):
        quat[i] = ti.cast(turn_quaternion(quat[i], spin[i], dt), real)


@ti.func
def nearest_image(dr, L):
    """dr to its nearest periodic image, for |dr| < 2.5 L (positions stay within a skin of
    [0, L) and the skin is below L / 3); cheaper than L * round(dr / L)."""
    h = 0.5 * L
    d = ti.cast(dr, ti.f64)  # differences of f32 positions are taken on in f64
    for a in ti.static(range(3)):
        for _ in ti.static(range(2)):
            if d[a] > h:
                d[a] -= L
            elif d[a] < -h:
                d[a] += L
    return d


# --------------------------------------------------------------------------- neighbours
@ti.kernel
def wrap_and_bin(pos: vec3a, ref: vec3a, dstart: f64a, cell: i32a, count: i32a, fill: i32a, L: ti.f64,
                 ncell: ti.i32, real: ti.template()):
    """Positions into [0, L) (all clocks equal), reference positions for displacements (and the
    displacements zeroed), and the cell of every sphere counted (first pass of the counting
    sort)."""
    for c in count:
        count[c] = 0
        fill[c] = 0
    for i in pos:
        x = pos[i] - L * ti.floor(pos[i] / L)
        for a in ti.static(range(3)):
            if x[a] >= L:
                x[a] = 0.0
        pos[i] = ti.cast(x, real)
        ref[i] = pos[i]
        dstart[i] = 0.0
        g = ti.min(ti.cast(ti.floor(x / L * ncell), ti.i32), ncell - 1)
        c = g[0] + ncell * (g[1] + ncell * g[2])
        cell[i] = c
        ti.atomic_add(count[c], 1)


@ti.kernel
def scatter_cells(pos: vec3a, cell: i32a, count: i32a, start: i32a, fill: i32a, sorted_ids: i32a,
                  sorted_pos: vec3a):
    """Prefix sum of the counts and the scatter by cell, with a copy of the positions in cell
    order (the list build then reads memory in sequence). The sum and the slots are serial: in
    a cell the spheres keep their order, so the spatial sort and every sum over spheres are the
    same from run to run (a parallel scatter ordered each cell by thread timing); the copy is
    parallel."""
    ti.loop_config(serialize=True)
    for c in range(count.shape[0]):
        if c == 0:
            start[0] = 0
        start[c + 1] = start[c] + count[c]
    ti.loop_config(serialize=True)
    for i in range(cell.shape[0]):
        c = cell[i]
        slot = start[c] + fill[c]
        fill[c] += 1
        sorted_ids[slot] = i
    for slot in range(cell.shape[0]):
        sorted_pos[slot] = pos[sorted_ids[slot]]


@ti.func
def pair_slots(i, ri, shift, lo, hi, sorted_pos: vec3a, sorted_ids: i32a, nbr: i32a, nn: i32a, cut2, cap):
    """Every sphere j in slots [lo, hi) within sqrt(cut2) of i (positions moved by ``shift``, a
    periodic image) goes into i's list and i into j's, each at a slot taken atomically (a slot
    beyond cap is counted but not written: the caller sees the overflow)."""
    d0 = shift - ri
    for s in range(lo, hi):
        dr = sorted_pos[s] + d0
        if dr.dot(dr) < cut2:
            j = sorted_ids[s]
            a = ti.atomic_add(nn[i], 1)
            b = ti.atomic_add(nn[j], 1)
            if a < cap:
                nbr[i * cap + a] = j
            if b < cap:
                nbr[j * cap + b] = i


@ti.kernel
def build_lists(sorted_pos: vec3a, cell: i32a, start: i32a, sorted_ids: i32a, nbr: i32a, nn: i32a,
                lc: i32a, par: f64a, ncell: ti.i32, cap: ti.i32) -> ti.i32:
    """Verlet lists: every pair within 1 + skin, each found once, from the half of the 27 cells
    around a sphere's cell that lies ahead of it (the rest of its own cell, the next cell of
    its row, and four rows of three cells), and written into both lists (ncell >= 3, the
    periodic image taken per neighbour cell, no rounding per pair). Against scanning all 27
    cells for every sphere this halves the distances taken (0.8x the time, N = 256 000, phi =
    0.1 and 0.3). The order within a list follows thread timing; no result depends on it
    (every use of a list takes a minimum by (time, partner), a minimum or a yes/no over all of
    it). Returns the longest list found if one overflowed the capacity, else 0."""
    L = par[P_L]
    cut2 = par[P_CUT2]
    for i in nn:
        nn[i] = 0
    for q in range(sorted_pos.shape[0]):
        i = sorted_ids[q]  # cell order: neighbouring spheres are read together
        ri = sorted_pos[q]
        c = cell[i]
        gx = c % ncell
        gy = (c // ncell) % ncell
        gz = c // (ncell * ncell)
        zero = ti.Vector([0.0, 0.0, 0.0], dt=ti.f64)
        row = ncell * (gy + ncell * gz)
        pair_slots(i, ri, zero, q + 1, start[row + gx + 1], sorted_pos, sorted_ids, nbr, nn, cut2, cap)
        x, sx = wrap(gx + 1, ncell, L)
        pair_slots(i, ri, ti.Vector([sx, 0.0, 0.0], dt=ti.f64), start[row + x], start[row + x + 1],
                   sorted_pos, sorted_ids, nbr, nn, cut2, cap)
        for k in range(4):  # the rows ahead: (dz, dy) = (0, 1), (1, -1), (1, 0), (1, 1)
            dz = 0 if k == 0 else 1
            dy = 1 if k == 0 else k - 2
            z, sz = wrap(gz + dz, ncell, L)
            y, sy = wrap(gy + dy, ncell, L)
            row = ncell * (y + ncell * z)
            if gx >= 1 and gx <= ncell - 2:  # the three cells of a row are one run of slots
                pair_slots(i, ri, ti.Vector([0.0, sy, sz], dt=ti.f64), start[row + gx - 1],
                           start[row + gx + 2], sorted_pos, sorted_ids, nbr, nn, cut2, cap)
            else:
                for dx in range(-1, 2):
                    x, sx = wrap(gx + dx, ncell, L)
                    pair_slots(i, ri, ti.Vector([sx, sy, sz], dt=ti.f64), start[row + x],
                               start[row + x + 1], sorted_pos, sorted_ids, nbr, nn, cut2, cap)
    for i in nn:
        if nn[i] > cap:
            ti.atomic_max(lc[L_OVERFLOW], nn[i])
            nn[i] = cap
    return lc[L_OVERFLOW]


BOUND_CHUNKS = 64  # displacement_bound reduces per chunk first: no contended atomics


@ti.func
def top2(m1, m2, d):
    """(m1, m2) the two largest values seen (as a multiset) after seeing d."""
    if d > m1:
        m2 = m1
        m1 = d
    elif d > m2:
        m2 = d
    return m1, m2


@ti.func
def sum_of_top2(chunk: f64a):
    """chunk[2 BOUND_CHUNKS] = the sum of the two largest of the chunks' pairs (called serially)."""
    m1, m2 = 0.0, 0.0
    for c in range(2 * BOUND_CHUNKS):
        m1, m2 = top2(m1, m2, chunk[c])
    chunk[2 * BOUND_CHUNKS] = m1 + m2


@ti.kernel
def displacement_bound(pos: vec3a, vel: vec3a, ref: vec3a, dstart: f64a, path: f64a, chunk: f64a,
                       dt: ti.f64, use_path: ti.i32) -> ti.f64:
    """The sum of the two largest bounds on a sphere's displacement since the last build over
    the step: |r_i - ref_i| at the step's start plus |v_i| dt (before the step, use_path = 0,
    which also stores the start displacement and zeroes the path flown) or plus the path
    actually flown (after it).
    Reduced per chunk, then serially over the chunks (float atomics on one word serialise)."""
    n = pos.shape[0]
    per = (n + BOUND_CHUNKS - 1) // BOUND_CHUNKS
    for c in range(BOUND_CHUNKS):
        m1, m2 = 0.0, 0.0
        for i in range(c * per, ti.min(n, (c + 1) * per)):
            d = 0.0
            if use_path:
                d = dstart[i] + path[i]
            else:
                d0 = (pos[i] - ref[i]).norm()
                dstart[i] = d0
                path[i] = 0.0
                d = d0 + vel[i].norm() * dt
            m1, m2 = top2(m1, m2, d)
        chunk[2 * c] = m1
        chunk[2 * c + 1] = m2
    ti.loop_config(serialize=True)
    for k in range(1):
        sum_of_top2(chunk)
    return chunk[2 * BOUND_CHUNKS]


@ti.kernel
def top_speeds(vel: vec3a, chunk: f64a) -> ti.f64:
    """The sum of the two largest speeds (reduced per chunk, as displacement_bound)."""
    n = vel.shape[0]
    per = (n + BOUND_CHUNKS - 1) // BOUND_CHUNKS
    for c in range(BOUND_CHUNKS):
        m1, m2 = 0.0, 0.0
        for i in range(c * per, ti.min(n, (c + 1) * per)):
            m1, m2 = top2(m1, m2, vel[i].norm())
        chunk[2 * c] = m1
        chunk[2 * c + 1] = m2
    ti.loop_config(serialize=True)
    for k in range(1):
        sum_of_top2(chunk)
    return chunk[2 * BOUND_CHUNKS]


# --------------------------------------------------------------------------- prediction
@ti.func
def pair_time(a, b, pos: vec3a, vel: vec3a, clock: f64a, L, tol):
    """(time, overlap flag) of the next contact of a and b at or after their common clock.

    Computed from the lower index, so both spheres see the same bits. Overlapping and
    approaching: the common clock (collide at once); overlapping and receding: never. The flag
    is 1 when the pair overlaps beyond round-off (|r|^2 - 1 < -tol) at the common clock: an
    out-of-order event.
    """
    p, q = a, b
    if b < a:
        p, q = b, a
    cp, cq = clock[p], clock[q]
    t = ti.max(cp, cq)
    dv = vel[q] - vel[p]
    dr = (pos[q] + vel[q] * (t - cq)) - (pos[p] + vel[p] * (t - cp))
    dr = nearest_image(dr, L)
    flag = 0
    if dr.dot(dr) - 1.0 < -tol:
        flag = 1
    return contact_time(dr, dv, t), flag


@ti.func
def earlier(t1, p1, t2, p2):
    """Lexicographic (time, partner) order, so that ties are broken the same in every run."""
    return t1 < t2 or (t1 == t2 and p1 < p2)


@ti.func
def predict(i, pos: vec3a, vel: vec3a, clock: f64a, nbr: i32a, nn: i32a, cand_t: f64a, cand_p: i32a,
            cap, L, tol):
    """Earliest candidate of i over its whole list; returns the number of overlaps seen."""
    best_t = INF
    best_p = NONE
    viol = 0
    for m in range(nn[i]):
        j = nbr[i * cap + m]
        t, f = pair_time(i, j, pos, vel, clock, L, tol)
        viol += f
        if earlier(t, j, best_t, best_p):
            best_t = t
            best_p = j
    cand_t[i] = best_t
    cand_p[i] = best_p
    return viol


@ti.kernel
def predict_all(pos: vec3a, vel: vec3a, clock: f64a, nbr: i32a, nn: i32a, cand_t: f64a,
                cand_p: i32a, lc: i32a, par: f64a, cap: ti.i32):
    L = par[P_L]
    tol = par[P_TOL]
    for i in pos:
        v = predict(i, pos, vel, clock, nbr, nn, cand_t, cand_p, cap, L, tol)
        if v > 0:
            ti.atomic_add(lc[L_VIOL], v)


@ti.kernel
def renew_candidates(pos: vec3a, vel: vec3a, clock: f64a, ref_old: vec3a, nbr: i32a, nn: i32a,
                     cand_t: f64a, cand_p: i32a, par: f64a, old_cut2: ti.f64, cap: ti.i32):
    """Candidates after a rebuild, computing pair times only for the pairs new in the lists.

    A sphere's candidate is the earliest contact over its old list (kept so by every
    re-prediction), and a pair was in the old list iff its reference positions were closer
    than the old cut-off (tested here with a relative margin of 1e-12, so that a pair on the
    edge counts as new and is computed). So the new candidate is the old one or an earlier
    contact with a new pair; a sphere whose partner left its list is predicted in full."""
    L = par[P_L]
    tol = par[P_TOL]
    margin2 = old_cut2 * (1.0 - 1e-12)
    for i in pos:
        bt = cand_t[i]
        bp = cand_p[i]
        found = bp == NONE
        for m in range(nn[i]):
            j = nbr[i * cap + m]
            if j == bp:
                found = True
            d = nearest_image(ref_old[j] - ref_old[i], L)
            if d.dot(d) >= margin2:
                t, f = pair_time(i, j, pos, vel, clock, L, tol)
                if earlier(t, j, bt, bp):
                    bt = t
                    bp = j
        if found:
            cand_t[i] = bt
            cand_p[i] = bp
        else:
            predict(i, pos, vel, clock, nbr, nn, cand_t, cand_p, cap, L, tol)


# --------------------------------------------------------------------------- rounds
@ti.func
def select(i, t1, cand_t: f64a, cand_p: i32a, nbr: i32a, nn: i32a, cap, exact: ti.template()):
    """Is the pair (i, p_i) resolvable now (seen from its lower index)?"""
    ok = False
    t = cand_t[i]
    if t < t1:
        j = cand_p[i]
        if j > i and cand_p[j] == i:
            ok = True
            if ti.static(exact):
                # the partners themselves are skipped: their candidate is this pair, whose time
                # each may have computed at another moment (a last-bit difference would deadlock)
                for m in range(nn[i]):
                    k = nbr[i * cap + m]
                    if k != j and cand_t[k] < t:
                        ok = False
                        break
                if ok:
                    for m in range(nn[j]):
                        k = nbr[j * cap + m]
                        if k != i and cand_t[k] < t:
                            ok = False
                            break
    return ok


@ti.func
def round_status(lc: i32a, exact: ti.template()):
    """GO (pairs to resolve), DONE (no sphere pending), DEADLOCK (pending spheres but no pair
    selectable: ties) or, in the exact rule, OVERLAP (an out-of-order event was seen)."""
    status = GO
    if lc[L_PAIRS] == 0:
        status = DONE if lc[L_PEND] == 0 else DEADLOCK
    if ti.static(exact):
        if lc[L_VIOL] > 0 or lc[L_LATE] > 0:
            status = OVERLAP
    return status


@ti.kernel
def start_step(t1: ti.f64, rid: ti.i32, cand_t: f64a, cand_p: i32a, nbr: i32a, nn: i32a,
               pend: i32a, pend_mark: i32a, pair_i: i32a, lc: i32a, cap: ti.i32,
               exact: ti.template()) -> ti.i32:
    """The pending spheres (candidate before t1) and the first round's pairs; returns the
    status (round_status)."""
    for k in range(1):
        lc[L_PEND] = 0
        lc[L_PAIRS] = 0
        lc[L_NEXT] = 0
    for i in cand_t:
        if cand_t[i] < t1:
            pend[ti.atomic_add(lc[L_PEND], 1)] = i
            pend_mark[i] = rid
    for q in range(lc[L_PEND]):
        i = pend[q]
        if select(i, t1, cand_t, cand_p, nbr, nn, cap, exact):
            pair_i[ti.atomic_add(lc[L_PAIRS], 1)] = i
    return round_status(lc, exact)


@ti.func
def collide(i, j, t, pos: vec3a, vel: vec3a, spin: vec3a, clock: f64a, path: f64a, quat: vec4a,
            last: f64a, lc: i32a, tot: i64a, energy: f64a, L, overlap_tol, e, beta, mu, k, t_c, epoch, scale,
            rec_i: i32a, rec_j: i32a, rec_t: f64a, ident: i32a,
            rough: ti.template(), friction: ti.template(), tc: ti.template(),
            orientation: ti.template(), record: ti.template(), real: ti.template()):
    """Bring i and j to t and apply the collision rule (granular.collision.resolve), with the TC
    model on physical time as in edmd. A pair overlapping at t beyond round-off is a late
    (out-of-order) collision: counted in lc[L_LATE]."""
    bring_to(i, t, pos, vel, clock, path, spin, quat, orientation, real)
    bring_to(j, t, pos, vel, clock, path, spin, quat, orientation, real)
    dr = nearest_image(pos[j] - pos[i], L)
    r2 = dr.dot(dr)
    if r2 - 1.0 < -overlap_tol:
        ti.atomic_add(lc[L_LATE], 1)
    nrm = dr / ti.sqrt(r2)
    t_phys = epoch + scale * t
    elastic = False
    if ti.static(tc):
        elastic = tc_elastic(t_phys, last[i], last[j], t_c)
        last[i] = t_phys
        last[j] = t_phys
    w1 = ti.Vector([0.0, 0.0, 0.0], dt=ti.f64)
    w2 = ti.Vector([0.0, 0.0, 0.0], dt=ti.f64)
    if ti.static(rough):
        w1 = spin[i]
        w2 = spin[j]
    dv, dw, de = resolve(nrm, vel[i], vel[j], w1, w2, e, beta, mu, k, elastic, rough, friction)
    vel[i] = ti.cast(vel[i] + dv, real)
    vel[j] = ti.cast(vel[j] - dv, real)
    if ti.static(rough):
        spin[i] = ti.cast(w1 + dw, real)
        spin[j] = ti.cast(w2 + dw, real)
    ti.atomic_add(energy[0], de / (scale * scale))
    ti.atomic_add(tot[T_COLL], ti.cast(1, ti.i64))
    if ti.static(record):
        slot = ti.atomic_add(tot[T_REC], ti.cast(1, ti.i64))
        if slot < rec_i.shape[0]:
            a, b = ident[i], ident[j]  # the state's indices (spheres are sorted in space here)
            rec_i[slot] = ti.min(a, b)
            rec_j[slot] = ti.max(a, b)
            rec_t[slot] = t_phys


@ti.func
def resolve_pairs(rid, pair_i: i32a, pair_j: i32a, cand_t: f64a, cand_p: i32a,
                  pos: vec3a, vel: vec3a, spin: vec3a, clock: f64a, path: f64a, quat: vec4a,
                  last: f64a, col_mark: i32a, lc: i32a, tot: i64a, energy: f64a, par: f64a,
                  rec_i: i32a, rec_j: i32a, rec_t: f64a, ident: i32a,
                  rough: ti.template(), friction: ti.template(), tc: ti.template(),
                  orientation: ti.template(), record: ti.template(), real: ti.template()):
    """Resolve the selected pairs, each at its own candidate time (disjoint, so no races)."""
    for _ in range(1):
        lc[L_RESOLVED] = lc[L_RESOLVED] + lc[L_PAIRS]
    L = par[P_L]
    tol = par[P_TOL]
    e, beta, mu, k, t_c = par[P_E], par[P_BETA], par[P_MU], par[P_K], par[P_TC]
    epoch, scale = par[P_EPOCH], par[P_SCALE]
    for q in range(lc[L_PAIRS]):
        i = pair_i[q]
        j = cand_p[i]
        pair_j[q] = j
        collide(i, j, cand_t[i], pos, vel, spin, clock, path, quat, last, lc, tot, energy, L, tol, e, beta,
                mu, k, t_c, epoch, scale, rec_i, rec_j, rec_t, ident, rough, friction, tc, orientation, record,
                real)
        col_mark[i] = rid
        col_mark[j] = rid


@ti.func
def join_pending(i, rid, t1, cand_t: f64a, pend_mark: i32a, pend_next: i32a, lc: i32a):
    """Sphere i onto the next pending list if its candidate lies before t1 (once per round)."""
    if cand_t[i] < t1:
        if ti.atomic_max(pend_mark[i], rid) != rid:
            pend_next[ti.atomic_add(lc[L_NEXT], 1)] = i


@ti.func
def repredict(rid, t1, pair_i: i32a, pair_j: i32a, pend: i32a, pend_next: i32a,
              cand_t: f64a, cand_p: i32a, pos: vec3a, vel: vec3a, clock: f64a,
              nbr: i32a, nn: i32a, col_mark: i32a, touch_mark: i32a, pend_mark: i32a, lc: i32a,
              par: f64a, cap, exact: ti.template()):
    """After a round, in one launch: new candidates for the collided spheres (full) and their
    neighbours (full if their partner collided, else only against the collided spheres), the
    new pending list, and the next round's pairs. A neighbour is updated by whichever collided
    sphere claims it first (touch_mark); the update reads only states, which no one writes
    here, so the claims need no second pass."""
    L = par[P_L]
    tol = par[P_TOL]
    for k in range(1):
        lc[L_NEXT] = 0
    for q in range(2 * lc[L_PAIRS]):
        i = pair_i[q // 2] if q % 2 == 0 else pair_j[q // 2]
        v = predict(i, pos, vel, clock, nbr, nn, cand_t, cand_p, cap, L, tol)
        for m in range(nn[i]):
            kk = nbr[i * cap + m]
            if col_mark[kk] != rid and ti.atomic_max(touch_mark[kk], rid) != rid:
                p = cand_p[kk]
                if p != NONE and col_mark[p] == rid:
                    v += predict(kk, pos, vel, clock, nbr, nn, cand_t, cand_p, cap, L, tol)
                else:
                    bt = cand_t[kk]
                    bp = p
                    for mm in range(nn[kk]):
                        j = nbr[kk * cap + mm]
                        if col_mark[j] == rid:
                            t, f = pair_time(kk, j, pos, vel, clock, L, tol)
                            v += f
                            if earlier(t, j, bt, bp):
                                bt = t
                                bp = j
                    cand_t[kk] = bt
                    cand_p[kk] = bp
                join_pending(kk, rid, t1, cand_t, pend_mark, pend_next, lc)
        join_pending(i, rid, t1, cand_t, pend_mark, pend_next, lc)
        if v > 0:
            ti.atomic_add(lc[L_VIOL], v)
    for q in range(lc[L_PEND]):
        join_pending(pend[q], rid, t1, cand_t, pend_mark, pend_next, lc)
    for k in range(1):
        lc[L_PEND] = lc[L_NEXT]
        lc[L_PAIRS] = 0
        lc[L_ROUNDS] = lc[L_ROUNDS] + 1
    for q in range(lc[L_PEND]):
        i = pend_next[q]
        if select(i, t1, cand_t, cand_p, nbr, nn, cap, exact):
            pair_i[ti.atomic_add(lc[L_PAIRS], 1)] = i


@ti.kernel
def play_round(rid: ti.i32, t1: ti.f64, pair_i: i32a, pair_j: i32a, pend: i32a, pend_next: i32a,
               cand_t: f64a, cand_p: i32a, pos: vec3a, vel: vec3a, spin: vec3a, clock: f64a,
               path: f64a, quat: vec4a, last: f64a, nbr: i32a, nn: i32a, col_mark: i32a,
               touch_mark: i32a, pend_mark: i32a, lc: i32a, tot: i64a, energy: f64a, par: f64a,
               rec_i: i32a, rec_j: i32a, rec_t: f64a, ident: i32a, cap: ti.i32,
               rough: ti.template(), friction: ti.template(), tc: ti.template(),
               orientation: ti.template(), record: ti.template(), real: ti.template(),
               exact: ti.template()) -> ti.i32:
    """One round in one launch (at N = 1e4 a launch costs as much as a round's work):
    the selected pairs resolved, the candidates they touch predicted again, the next round's
    pairs selected; returns the status (round_status)."""
    resolve_pairs(rid, pair_i, pair_j, cand_t, cand_p, pos, vel, spin, clock, path, quat, last,
                  col_mark, lc, tot, energy, par, rec_i, rec_j, rec_t, ident,
                  rough, friction, tc, orientation, record, real)
    repredict(rid, t1, pair_i, pair_j, pend, pend_next, cand_t, cand_p, pos, vel, clock, nbr, nn,
              col_mark, touch_mark, pend_mark, lc, par, cap, exact)
    return round_status(lc, exact)


# --------------------------------------------------------------------------- serial repair
@ti.func
def schedule(i, tree_t: f64a, tree_id: i32a, cand_t: f64a, leaves):
    """Sphere i's candidate time into the tournament tree (tournament.py)."""
    tournament.update(i, cand_t[i], tree_t, tree_id, leaves)


@ti.kernel
def serial_step(t1: ti.f64, max_events: ti.i32, tree_t: f64a, tree_id: i32a, leaves: ti.i32,
                cand_t: f64a, cand_p: i32a, pos: vec3a, vel: vec3a, spin: vec3a, clock: f64a,
                path: f64a, quat: vec4a, last: f64a, nbr: i32a, nn: i32a, lc: i32a, tot: i64a,
                energy: f64a, par: f64a, rec_i: i32a, rec_j: i32a, rec_t: f64a, ident: i32a, cap: ti.i32,
                rough: ti.template(), friction: ti.template(), tc: ti.template(),
                orientation: ti.template(), record: ti.template(), real: ti.template()):
    """The exact repair: the step replayed as serial event-driven MD on the Verlet lists
    (tournament tree over the candidates). lc[L_NEXT] = 1 if events were left (collapse)."""
    L = par[P_L]
    tol = par[P_TOL]
    e, beta, mu, k, t_c = par[P_E], par[P_BETA], par[P_MU], par[P_K], par[P_TC]
    epoch, scale = par[P_EPOCH], par[P_SCALE]
    n = cand_t.shape[0]
    for leaf in range(leaves):
        tree_id[leaves + leaf] = leaf
        tree_t[leaves + leaf] = INF
        if leaf < n:
            tree_t[leaves + leaf] = cand_t[leaf]
    ti.loop_config(serialize=True)
    for q in range(leaves - 1):
        tournament.play(leaves - 1 - q, tree_t, tree_id)
    lc[L_NEXT] = 0
    ti.loop_config(serialize=True)
    for it in range(max_events + 1):
        i = tree_id[1]
        t = tree_t[1]
        if t >= t1:
            break
        if it == max_events:
            lc[L_NEXT] = 1
            break
        j = cand_p[i]
        collide(i, j, t, pos, vel, spin, clock, path, quat, last, lc, tot, energy, L, tol, e, beta,
                mu, k, t_c, epoch, scale, rec_i, rec_j, rec_t, ident, rough, friction, tc, orientation, record,
                real)
        for s in range(2):
            c = i if s == 0 else j
            predict(c, pos, vel, clock, nbr, nn, cand_t, cand_p, cap, L, tol)
            schedule(c, tree_t, tree_id, cand_t, leaves)
        for s in range(2):
            c = i if s == 0 else j
            for m in range(nn[c]):
                kk = nbr[c * cap + m]
                if kk != i and kk != j:
                    p = cand_p[kk]
                    if p == i or p == j:
                        predict(kk, pos, vel, clock, nbr, nn, cand_t, cand_p, cap, L, tol)
                    else:
                        t2, f = pair_time(kk, c, pos, vel, clock, L, tol)
                        if earlier(t2, c, cand_t[kk], p):
                            cand_t[kk] = t2
                            cand_p[kk] = c
                    schedule(kk, tree_t, tree_id, cand_t, leaves)


# --------------------------------------------------------------------------- whole-system passes
@ti.kernel
def finish_step(t1: ti.f64, pos: vec3a, vel: vec3a, clock: f64a, path: f64a, spin: vec3a,
                quat: vec4a, tot: i64a, orientation: ti.template(), real: ti.template()) -> ti.i64:
    """Everyone to the end of the step; returns the number of collisions so far."""
    for i in pos:
        bring_to(i, t1, pos, vel, clock, path, spin, quat, orientation, real)
    return tot[T_COLL]


@ti.kernel
def copy_state(src_pos: vec3a, src_vel: vec3a, src_spin: vec3a, src_clock: f64a, src_path: f64a,
               src_last: f64a, src_quat: vec4a, src_t: f64a, src_p: i32a, src_tot: i64a,
               src_energy: f64a, dst_pos: vec3a, dst_vel: vec3a, dst_spin: vec3a, dst_clock: f64a,
               dst_path: f64a, dst_last: f64a, dst_quat: vec4a, dst_t: f64a, dst_p: i32a,
               dst_tot: i64a, dst_energy: f64a,
               rough: ti.template(), tc: ti.template(), orientation: ti.template()):
    """A checkpoint (state, paths flown, candidates, totals) copied one way or the other."""
    for i in src_pos:
        dst_pos[i] = src_pos[i]
        dst_vel[i] = src_vel[i]
        dst_clock[i] = src_clock[i]
        dst_path[i] = src_path[i]
        dst_t[i] = src_t[i]
        dst_p[i] = src_p[i]
        if ti.static(rough):
            dst_spin[i] = src_spin[i]
        if ti.static(tc):
            dst_last[i] = src_last[i]
        if ti.static(orientation):
            dst_quat[i] = src_quat[i]
    for k in range(1):
        dst_tot[0] = src_tot[0]
        dst_tot[1] = src_tot[1]
        dst_energy[0] = src_energy[0]


@ti.kernel
def into_state(work: vec3a, state: vec3a, ident: i32a):
    """Working array (slot k holds sphere ident[k]) into the state's order, in f64."""
    for k in work:
        state[ident[k]] = ti.cast(work[k], ti.f64)


@ti.kernel
def from_state(state: vec3a, work: vec3a, ident: i32a, real: ti.template()):
    """The state's array into working order, rounded to ``real``."""
    for k in work:
        work[k] = ti.cast(state[ident[k]], real)


@ti.kernel
def permute(src: vec3a, dst: vec3a, perm: i32a):
    """dst[q] = src[perm[q]] (vectors or scalars): the spatial sort of a per-sphere array."""
    for q in dst:
        dst[q] = src[perm[q]]


@ti.kernel
def permute_partners(src: i32a, dst: i32a, perm: i32a, slot_of: i32a):
    """Candidate partners after the sort: dst[q] = the new slot of src[perm[q]]."""
    for q in perm:
        slot_of[perm[q]] = q
    for q in dst:
        p = src[perm[q]]
        dst[q] = slot_of[p] if p != NONE else NONE


@ti.kernel
def identity(ids: i32a):
    for q in ids:
        ids[q] = q


@ti.kernel
def scale_velocities(factor: ti.f64, drift: vec3, vel: vec3a, spin: vec3a, clock: f64a, rough: ti.template(),
                     real: ti.template()):
    """v <- (v - drift) factor, w <- w factor; clocks restart at 0 (all equal before).
    ``drift`` is the mean velocity, zero but for round-off (see Engine._begin_rescale)."""
    for i in vel:
        vel[i] = ti.cast((vel[i] - drift) * factor, real)
        clock[i] = 0.0
        if ti.static(rough):
            spin[i] = ti.cast(spin[i] * factor, real)


@ti.kernel
def min_gap(pos: vec3a, nbr: i32a, nn: i32a, par: f64a, cap: ti.i32, out: f64a):
    """out[0] = min over listed pairs of (distance - 1), all clocks equal: each pair once (from
    its lower index), the square root taken of the smallest squared distance only."""
    L = par[P_L]
    for k in range(1):
        out[0] = INF
    for i in pos:
        d2 = INF
        for m in range(nn[i]):
            j = nbr[i * cap + m]
            if j > i:
                dr = nearest_image(pos[j] - pos[i], L)
                d2 = ti.min(d2, dr.dot(dr))
        if d2 < INF:
            ti.atomic_min(out[0], ti.sqrt(d2) - 1.0)


# --------------------------------------------------------------------------- the engine
class SteppedEngine(Engine):
    """Parallel time-stepped engine (see the module docstring).

    ``settings`` is the scene's ``[engine]`` section (rule, step_fraction, skin, precision);
    ``resolution``, ``step_fraction`` and ``skin`` override it (tests, benchmarks);
    ``list_steps`` is how many steps the automatic skin lets a list last, ``sort_every`` how
    many list rebuilds pass between spatial sorts (0: never).
    ``record=True`` keeps every collision (pair, physical time) for tests, see
    :meth:`collision_record`. More than ``max_rounds`` rounds in one step is taken for
    inelastic collapse.

    ``advance(until_collisions=c)`` stops at the end of the step in which the c-th collision
    happens (so usually a few collisions later); ``until_time`` is met exactly (the last step
    is cut there).
    """

    name = "stepped"

    def __init__(self, *args, settings=None, resolution: str | None = None,
                 step_fraction: float | None = None, skin: float | None = None,
                 list_steps: float = 1.0, sort_every: int = SORT_EVERY,
                 record: bool = False, record_capacity: int = 1_000_000, max_rounds: int = 100_000,
                 **kwargs):
        super().__init__(*args, **kwargs)
        get = lambda name, default: getattr(settings, name, default) if settings is not None else default
        self.precision = get("precision", "f64")
        if self.precision not in ("f64", "f32"):
            raise ValueError(f"engine.precision = {self.precision!r}: expected 'f64' or 'f32'")
        self.real = ti.f32 if self.precision == "f32" else ti.f64
        self.resolution = resolution or get("rule", "exact")
        if self.resolution not in ("exact", "mutual"):
            raise ValueError(f"engine.rule = {self.resolution!r}: expected 'exact' or 'mutual'")
        self.exact = self.resolution == "exact"
        self.step_fraction = step_fraction or get("step_fraction", 0.15)
        self.fixed_skin = skin if skin is not None else get("skin", None)
        self.list_steps = list_steps
        self.max_rounds = max_rounds
        self.record = record

        st = self.state
        n, L = st.n, st.box_length
        self.phi = n * math.pi / (6 * L ** 3)
        self.max_skin = L / 3.0 - 1.0 - 1e-9  # at least 3 cells of edge 1 + skin
        if self.max_skin <= 0.0:
            raise ValueError(f"box edge {L:.3g} too small for the stepped engine (needs > 3 diameters)")

        def arr(dtype, size, value=0):
            a = ti.ndarray(dtype, shape=max(1, size))
            a.fill(value)
            return a

        def vec(size, value=0.0):
            a = ti.Vector.ndarray(3, ti.f64, shape=max(1, size))
            a.fill(value)
            return a

        def vec_real(size, k=3):
            return ti.Vector.ndarray(k, self.real, shape=max(1, size))

        r = self.rule
        self.orientation = st.orientation is not None
        self._vec_real = vec_real
        # working copies in the engine's precision, slot k holding the state's sphere ident[k]
        # (spheres are sorted in space at every sort_every-th list rebuild), published into
        # the state when advance returns
        self.sort_every = sort_every
        self._spare = {}  # the other buffer of every array the sort permutes (made at the first sort)
        self.ident = ti.ndarray(ti.i32, shape=n)
        identity(self.ident)
        self.pos, self.vel = vec_real(n), vec_real(n)
        # a smooth gas never writes spins; they are read in working order only to turn orientations
        self.own_spin = r.rough or self.orientation
        self.spin = vec_real(n) if self.own_spin else st.spin
        self.quat = vec_real(n if self.orientation else 1, 4)
        self.clock = arr(ti.f64, n)
        self._exchange(to_state=False)
        self.overlap_tol = OVERLAP_TOL if self.precision == "f64" else F32_TOL_PER_LENGTH * (L + 1.0)
        self.last = arr(ti.f64, n if r.tc else 1, -INF)  # physical time of the last collision
        self.cand_t, self.cand_p = arr(ti.f64, n, INF), arr(ti.i32, n, NONE)
        self.path, self.dstart = arr(ti.f64, n), arr(ti.f64, n)
        self.bound_chunks = arr(ti.f64, 2 * BOUND_CHUNKS + 1)
        self.ref, self.ref_old = vec(n), vec(n)
        self.cell, self.sorted_ids = arr(ti.i32, n), arr(ti.i32, n)
        self.sorted_pos = vec(n)
        self.col_mark, self.touch_mark, self.pend_mark = (arr(ti.i32, n, -1) for _ in range(3))
        self.pend, self.pend_next = arr(ti.i32, n), arr(ti.i32, n)
        self.pair_i, self.pair_j = arr(ti.i32, n // 2 + 1), arr(ti.i32, n // 2 + 1)
        self.lc = arr(ti.i32, 8)
        self.tot = arr(ti.i64, 2)
        self.energy = arr(ti.f64, 1)
        self.gap = arr(ti.f64, 1)
        self.par = ti.ndarray(ti.f64, shape=10)
        self.nn = arr(ti.i32, n)
        self.cap = 0
        self.nbr = None
        self.ncell = 0
        self.skin = 0.0
        # the checkpoint
        self._vec, self._arr = vec, arr
        self.ck = self._checkpoint()  # at the step's start
        self.ck_split = None  # at the start of the second half of a split step (made when needed)
        self.leaves = 1 << max(1, (n - 1).bit_length())
        self.tree_t, self.tree_id = arr(ti.f64, 2 * self.leaves, INF), arr(ti.i32, 2 * self.leaves)
        cap_rec = record_capacity if record else 1
        self.rec_i, self.rec_j, self.rec_t = arr(ti.i32, cap_rec), arr(ti.i32, cap_rec), arr(ti.f64, cap_rec)

        self._rid = 0
        self.stats = dict(steps=0, rounds=0, parallel_collisions=0, rebuilds=0, violations=0,
                          late_collisions=0, repairs=0, split_repairs=0, deadlocks=0, sorts=0, redone_steps=0,
                          serial_collisions=0, time_stepped=0.0)
        self._largest_overlap = 0.0
        self._candidates_valid = False  # False until predicted, and after a rescale
        self.clock.fill(0.0)
        st.clock.fill(0.0)
        self._write_par()
        self._dt = self._step_length()
        self._rebuild(self._dt)
        self._check_overlap()
        self._synced = True

    # ------------------------------------------------------------------ helpers
    def _write_par(self) -> None:
        st = self.state
        cut = 1.0 + self.skin
        values = [st.box_length, self.normal_restitution, self.tangential_restitution, self.friction,
                  st.inertia_factor, self.tc, self._epoch, st.velocity_scale, cut * cut,
                  self.overlap_tol]
        self.par.from_numpy(np.array(values, dtype=np.float64))

    def _step_length(self) -> float:
        """Internal step length: step_fraction Enskog mean free times at the current T."""
        t_internal = self.temperatures()[0] * self.state.velocity_scale ** 2
        if not t_internal > 0.0:
            return INF
        return self.step_fraction * theory.mean_free_time(self.phi, t_internal)

    def _auto_skin(self, dt: float) -> float:
        """Verlet skin: the scene's, or what the two fastest spheres close in ``list_steps``
        steps (so that a list lasts that long), kept between 0.1 and what the box allows."""
        if self.fixed_skin is not None:
            return min(self.fixed_skin, self.max_skin)
        s = SKIN_MARGIN * self.list_steps * self._top_speeds * (dt if math.isfinite(dt) else 0.0)
        return min(max(s, 0.1), self.max_skin)

    def _rebuild(self, dt: float) -> None:
        """Verlet lists from a cell list (counting sort), then the candidates: renewed from
        the new pairs only while they are valid, else predicted for everyone."""
        st = self.state
        old_cut2 = (1.0 + self.skin) ** 2
        self._top_speeds = top_speeds(self.vel, self.bound_chunks)  # the two largest, summed
        self.skin = self._auto_skin(dt)
        self._write_par()
        L = st.box_length
        self.ref, self.ref_old = self.ref_old, self.ref  # the last build's references, kept
        ncell = max(3, int(math.floor(L / (1.0 + self.skin))))
        if ncell != self.ncell:
            self.ncell = ncell
            self.count = ti.ndarray(ti.i32, shape=ncell ** 3)
            self.fill = ti.ndarray(ti.i32, shape=ncell ** 3)
            self.start = ti.ndarray(ti.i32, shape=ncell ** 3 + 1)
        wrap_and_bin(self.pos, self.ref, self.dstart, self.cell, self.count, self.fill, L, ncell,
                     self.real)
        scatter_cells(self.pos, self.cell, self.count, self.start, self.fill, self.sorted_ids,
                      self.sorted_pos)
        if self.sort_every and self.stats["rebuilds"] % self.sort_every == 0:
            self._sort_spheres()
        if self.cap == 0:
            expected = 4.0 / 3.0 * math.pi * (1.0 + self.skin) ** 3 * 6 * self.phi / math.pi
            self._set_cap(int(2 * expected * theory.contact_value(self.phi) + 8))
        while True:
            self.lc.fill(0)
            need = build_lists(self.sorted_pos, self.cell, self.start, self.sorted_ids, self.nbr,
                               self.nn, self.lc, self.par, ncell, self.cap)
            if need <= self.cap:
                break
            self._set_cap(int(need * 1.5) + 4)
        self.stats["rebuilds"] += 1
        self.lc.fill(0)
        if self._candidates_valid:
            renew_candidates(self.pos, self.vel, self.clock, self.ref_old, self.nbr, self.nn,
                             self.cand_t, self.cand_p, self.par, old_cut2, self.cap)
        else:
            predict_all(self.pos, self.vel, self.clock, self.nbr, self.nn, self.cand_t,
                        self.cand_p, self.lc, self.par, self.cap)
            self._candidates_valid = True

    def _set_cap(self, cap: int) -> None:
        self.cap = cap
        self.nbr = ti.ndarray(ti.i32, shape=self.state.n * cap)

    def _exchange(self, to_state: bool) -> None:
        """The working copies into the state's order and f64 (to_state), or from the state."""
        st = self.state
        pairs = [(self.pos, st.position), (self.vel, st.velocity), (self.clock, st.clock)]
        if self.own_spin:
            pairs.append((self.spin, st.spin))
        if self.orientation:
            pairs.append((self.quat, st.orientation))
        for mine, theirs in pairs:
            if to_state:
                into_state(mine, theirs, self.ident)
            else:
                from_state(theirs, mine, self.ident, ti.f64 if mine is self.clock else self.real)

    def _sort_spheres(self) -> None:
        """Renumber the working slots in cell order (sorted_ids, just made by scatter_cells), so
        that spheres near in space are near in memory: every per-sphere array is permuted into
        a spare of its own shape (then the two swap), the candidate partners renumbered; the
        state keeps its order through ``ident``."""
        r, perm = self.rule, self.sorted_ids
        names = ["pos", "vel", "clock", "cand_t", "ident", "ref", "ref_old", "cell"]
        names += ["spin"] * self.own_spin + ["quat"] * self.orientation + ["last"] * r.tc
        for name in names:
            a = getattr(self, name)
            if name not in self._spare:
                self._spare[name] = (ti.Vector.ndarray(a.n, a.dtype, shape=a.shape) if hasattr(a, "n")
                                     else ti.ndarray(a.dtype, shape=a.shape))
            b = self._spare[name]
            permute(a, b, perm)
            setattr(self, name, b)
            self._spare[name] = a
        if "cand_p" not in self._spare:
            self._spare["cand_p"] = ti.ndarray(ti.i32, shape=self.state.n)
            self._spare["slot_of"] = ti.ndarray(ti.i32, shape=self.state.n)
        permute_partners(self.cand_p, self._spare["cand_p"], perm, self._spare["slot_of"])
        self.cand_p, self._spare["cand_p"] = self._spare["cand_p"], self.cand_p
        identity(self.sorted_ids)
        self.stats["sorts"] += 1

    def _velocity_and_spin(self):
        # the working copies (base.Engine.kinetic_sums); the state's while they are being made
        return (self.vel, self.spin) if "vel" in self.__dict__ else super()._velocity_and_spin()

    def _checkpoint(self) -> dict:
        n, r, vec, arr = self.state.n, self.rule, self._vec_real, self._arr
        return dict(pos=vec(n), vel=vec(n), spin=vec(n if r.rough else 1), clock=arr(ti.f64, n),
                    path=arr(ti.f64, n), last=arr(ti.f64, n if r.tc else 1),
                    quat=vec(n if self.orientation else 1, 4),
                    cand_t=arr(ti.f64, n), cand_p=arr(ti.i32, n), tot=arr(ti.i64, 2),
                    energy=arr(ti.f64, 1))

    def _copy(self, forward: bool, ck: dict | None = None) -> None:
        """Live state into the checkpoint ``ck`` (the step's by default), or back."""
        ck, r = ck or self.ck, self.rule
        live = (self.pos, self.vel, self.spin, self.clock, self.path, self.last, self.quat,
                self.cand_t, self.cand_p, self.tot, self.energy)
        saved = tuple(ck[k] for k in ("pos", "vel", "spin", "clock", "path", "last", "quat",
                                      "cand_t", "cand_p", "tot", "energy"))
        src, dst = (live, saved) if forward else (saved, live)
        copy_state(*src, *dst, r.rough, r.tc, self.orientation)

    def _bound(self, dt: float, use_path: bool) -> float:
        return displacement_bound(self.pos, self.vel, self.ref, self.dstart, self.path, self.bound_chunks,
                                  dt if math.isfinite(dt) else 0.0, int(use_path))

    def _parallel_rounds(self, t1: float) -> str:
        """Rounds until no candidate lies before t1: 'ok', 'overlap' or 'deadlock'."""
        r = self.rule
        self._rid += 1
        status = start_step(t1, self._rid, self.cand_t, self.cand_p, self.nbr, self.nn, self.pend,
                            self.pend_mark, self.pair_i, self.lc, self.cap, self.exact)
        rounds = 0
        while status == GO:
            rounds += 1
            if rounds > self.max_rounds:
                raise CollapseError(
                    f"inelastic collapse at t = {self.time:.6g}: more than {self.max_rounds} rounds "
                    f"in one step; switch on the TC model ([collision] tc = ...) to go on")
            self.stats["rounds"] += 1
            self._rid += 1
            status = play_round(self._rid, t1, self.pair_i, self.pair_j, self.pend, self.pend_next,
                                self.cand_t, self.cand_p, self.pos, self.vel, self.spin, self.clock,
                                self.path, self.quat, self.last, self.nbr, self.nn, self.col_mark,
                                self.touch_mark, self.pend_mark, self.lc, self.tot, self.energy,
                                self.par, self.rec_i, self.rec_j, self.rec_t, self.ident, self.cap,
                                r.rough, r.friction, r.tc, self.orientation, self.record, self.real,
                                self.exact)
            self.pend, self.pend_next = self.pend_next, self.pend
        return STATUS[status]

    def _serial(self, t1: float) -> None:
        r = self.rule
        before = int(self.tot.to_numpy()[T_COLL])
        serial_step(t1, 2**31 - 2, self.tree_t, self.tree_id, self.leaves, self.cand_t, self.cand_p,
                    self.pos, self.vel, self.spin, self.clock, self.path, self.quat, self.last,
                    self.nbr, self.nn, self.lc, self.tot, self.energy, self.par,
                    self.rec_i, self.rec_j, self.rec_t, self.ident, self.cap,
                    r.rough, r.friction, r.tc, self.orientation, self.record, self.real)
        self.stats["serial_collisions"] += int(self.tot.to_numpy()[T_COLL]) - before
        if self.lc.to_numpy()[L_NEXT]:
            raise CollapseError(f"inelastic collapse at t = {self.time:.6g} in a serial repair")

    def _resolve_interval(self, t0: float, t1: float, depth: int, ck: dict) -> None:
        """Every collision in [t0, t1), from a state synchronised at t0 and saved in ``ck``;
        leaves everyone at t1. The exact rule's repair: restore, then resolve the two halves
        the same way (an out-of-order event needs a chain of collisions inside one interval,
        so halves fail far less often), replaying serially below MAX_SPLITS halvings. A
        deadlock (ties) is replayed serially at once."""
        self.lc.fill(0)
        status = self._parallel_rounds(t1)
        c = self.lc.to_numpy()
        self.stats["parallel_collisions"] += int(c[L_RESOLVED])
        if status == "ok" or not (self.exact or status == "deadlock"):
            self.stats["violations"] += int(c[L_VIOL])
            self.stats["late_collisions"] += int(c[L_LATE])
        else:
            self.stats["repairs" if status == "overlap" else "deadlocks"] += 1
            self._copy(forward=False, ck=ck)
            if status == "overlap" and depth < MAX_SPLITS:
                self.stats["split_repairs"] += 1
                tm = t0 + 0.5 * (t1 - t0)
                self._resolve_interval(t0, tm, depth + 1, ck)
                if self.ck_split is None:
                    self.ck_split = self._checkpoint()
                self._copy(forward=True, ck=self.ck_split)
                self._resolve_interval(tm, t1, depth + 1, self.ck_split)
                return
            self.lc.fill(0)
            self._serial(t1)
        self._collisions = finish_step(t1, self.pos, self.vel, self.clock, self.path, self.spin,
                                       self.quat, self.tot, self.orientation, self.real)

    def _step(self, t1: float) -> float:
        """One step from self._now towards t1 (see the module docstring); returns where it
        ended: t1, or earlier when even fresh lists cannot hold the fastest spheres that long."""
        st = self.state
        dt = t1 - self._now
        fresh = False
        if self._bound(dt, use_path=False) > self.skin:
            self._rebuild(dt)
            fresh = True
            while self._top_speeds * dt > self.skin:  # the bound on fresh lists
                dt *= 0.5
            t1 = self._now + dt
        self._copy(forward=True)
        while True:
            self._resolve_interval(self._now, t1, 0, self.ck)
            if self._bound(dt, use_path=True) <= self.skin:
                break
            # a sphere flew further than the lists allow: redo the step with fresh lists
            self.stats["redone_steps"] += 1
            self._copy(forward=False)
            if fresh:  # collisions sped spheres up beyond fresh lists: a shorter step
                dt *= 0.5
                t1 = self._now + dt
            else:
                self._rebuild(dt)
                self._copy(forward=True)
                fresh = True
        self.stats["steps"] += 1
        self.stats["time_stepped"] += (t1 - self._now) * st.velocity_scale
        self._now = t1
        return t1

    def _check_overlap(self) -> None:
        min_gap(self.pos, self.nbr, self.nn, self.par, self.cap, self.gap)
        g = float(self.gap.to_numpy()[0])
        self._largest_overlap = max(0.0, -g) if math.isfinite(g) else 0.0

    # ------------------------------------------------------------------ interface
    @property
    def energy_lost(self) -> float:
        return float(self.energy.to_numpy()[0])

    def synchronise(self) -> None:
        """Every sphere is at the engine's time after a step; publish the working copies."""
        if not self._synced:
            self._exchange(to_state=True)
            self._synced = True

    def _advance(self, until_time: float, until_collisions: float) -> None:
        st = self.state
        t_stop = (until_time - self._epoch) / st.velocity_scale
        while self.collisions < until_collisions and self._now < t_stop:
            if self.stats["steps"] % 16 == 0:
                self._dt = self._step_length()
            t1 = min(self._now + self._dt, t_stop)
            if not math.isfinite(t1):
                break  # nothing moves and no time limit
            self._step(t1)
            self.collisions = self._collisions  # as the step's last finish_step counted
        self._check_overlap()
        if self.needs_rescale():
            self._rescale()
        self._synced = False

    def _rescale(self) -> None:
        """Rescale (see Engine._begin_rescale), then rebuild the lists and re-predict."""
        factor, drift = self._begin_rescale()
        scale_velocities(factor, drift, self.vel, self.spin, self.clock, self.rule.rough, self.real)
        self._write_par()
        self._dt = self._step_length()
        self._candidates_valid = False  # times restart at 0 with new velocities
        self._rebuild(self._dt)

    def collision_record(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(i, j, physical time) of every collision so far, i < j, in time order (record=True)."""
        if not self.record:
            raise RuntimeError("SteppedEngine(record=True) keeps the collision record")
        m = int(self.tot.to_numpy()[T_REC])
        if m > self.rec_i.shape[0]:
            raise RuntimeError(f"collision record overflow: {m} > record_capacity")
        i, j, t = (a.to_numpy()[:m] for a in (self.rec_i, self.rec_j, self.rec_t))
        order = np.lexsort((j, i, t))
        return i[order], j[order], t[order]

    def counters(self) -> dict:
        s = self.stats
        return {"rule": self.resolution, "steps": s["steps"], "rounds": s["rounds"],
                "collisions": self.collisions,
                "collisions_per_round": s["parallel_collisions"] / s["rounds"] if s["rounds"] else 0.0,
                "list_rebuilds": s["rebuilds"], "violations": s["violations"] + s["late_collisions"],
                "overlaps_seen": s["violations"], "late_collisions": s["late_collisions"],
                "repairs": s["repairs"], "split_repairs": s["split_repairs"], "deadlocks": s["deadlocks"], "redone_steps": s["redone_steps"],
                "serial_collisions": s["serial_collisions"], "spatial_sorts": s["sorts"], "largest_overlap": self._largest_overlap,
                "skin": self.skin, "neighbour_capacity": self.cap,
                "step_length": self._dt * self.state.velocity_scale,
                # steps are cut short at stops and halved when fresh lists cannot hold them
                "mean_step_flown": s["time_stepped"] / s["steps"] if s["steps"] else 0.0,
                "velocity_scale": self.state.velocity_scale}

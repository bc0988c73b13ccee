"""Free flight between collisions, shared by both engines: r advances linearly, w is constant,
so the orientation turns exactly by the angle |w| dt about w (physics.md, Particles)."""

import taichi as ti


@ti.func
def turn_quaternion(q, w, dt):
    """q' = (cos(|w|dt/2), sin(|w|dt/2) w/|w|) * q, renormalised (Hamilton product, w-x-y-z)."""
    omega = w.norm()
    out = q
    if omega > 0.0:
        half = 0.5 * omega * dt
        s = ti.sin(half) / omega
        a0, a1, a2, a3 = ti.cos(half), s * w[0], s * w[1], s * w[2]
        out = ti.Vector([
            a0 * q[0] - a1 * q[1] - a2 * q[2] - a3 * q[3],
            a0 * q[1] + a1 * q[0] + a2 * q[3] - a3 * q[2],
            a0 * q[2] - a1 * q[3] + a2 * q[0] + a3 * q[1],
            a0 * q[3] + a1 * q[2] - a2 * q[1] + a3 * q[0],
        ])
        out = out / out.norm()
    return out

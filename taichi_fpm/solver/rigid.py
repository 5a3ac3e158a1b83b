"""Rigid-body kinematics of the moving solids, inside kernels (paper §3.2-3.3).

A solid b moves as x(t) = c(t) + R(t) (x_ref - p) with c = p + d(t): a translation d (its
velocity ``body_u``, acceleration ``body_a``) and, where ``body_rot[b]`` is set, a rotation R
about the pivot p carried along by d (angular velocity ``body_w``, acceleration ``body_al``,
3-vectors; in 2D only the z component).  A material point at x then moves with
    u = u_d + w x r,      a = a_d + al x r + w x (w x r),      r = x - c,
the wall velocity and acceleration of Eqs. 8-9.  Bodies without rotation skip every term, so
a translating solid takes no rotation terms at all.
"""
import taichi as ti


@ti.func
def spin(w, r):
    """w x r for a 3-vector w and r of the dimension (2D: w = (0, 0, w_z))."""
    res = ti.Vector.zero(float, r.n)
    if ti.static(r.n == 2):
        res = ti.Vector([-w[2] * r[1], w[2] * r[0]])
    else:
        res = w.cross(r)
    return res


@ti.func
def velocity_at(f: ti.template(), b, x):
    """Velocity of the material point of solid b at x."""
    u = f.body_u[b]
    if f.body_rot[b]:
        u += spin(f.body_w[b], x - f.body_c[b])
    return u


@ti.func
def acceleration_at(f: ti.template(), b, x):
    """Acceleration of the material point of solid b at x, centripetal part included."""
    a = f.body_a[b]
    if f.body_rot[b]:
        r = x - f.body_c[b]
        w = f.body_w[b]
        a += spin(f.body_al[b], r) + spin(w, spin(w, r))
    return a


@ti.func
def to_box_frame(f: ti.template(), b, x):
    """x seen in the frame where solid b's box (box_lo/box_hi, translated only) is
    axis-aligned: turned back about the pivot."""
    y = x
    if f.body_rot[b]:
        y = f.body_c[b] + f.body_R[b].transpose() @ (x - f.body_c[b])
    return y


@ti.func
def from_box_frame(f: ti.template(), b, n):
    """A direction of the box frame (a wall normal) in the world frame."""
    m = n
    if f.body_rot[b]:
        m = f.body_R[b] @ n
    return m

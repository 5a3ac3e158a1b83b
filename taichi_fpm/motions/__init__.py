"""Prescribed rigid motions (kinematics only) for moving walls: wave-maker, sway, roll, tables.

Pure numpy (no Taichi, no scipy). The solver moves a group of wall particles rigidly with one
of these objects; every motion has the same *uniform* point API, so the solver can treat all
of them alike:

- ``transform(x0, t)``          positions at time t of the points whose *reference* positions
                                are ``x0`` (N, dim) (reference = zero displacement / zero angle;
                                for every default motion below this is the t = 0 configuration,
                                see "initial offset" below);
- ``point_velocity(x_t, t)``    velocity (N, dim) of the material points currently at ``x_t``;
- ``point_acceleration(x_t, t)`` their acceleration (N, dim), centripetal terms included.

Translations (``is_rotation = False``) also have ``displacement(t)``, ``velocity(t)``,
``acceleration(t)``: arrays (dim,) for a scalar t, (n, dim) for an array of n times; the motion
is along the coordinate axis ``axis``. Rotations (``is_rotation = True``) have ``angle(t)``,
``angular_velocity(t)``, ``angular_acceleration(t)`` (radians, rad/s, rad/s^2 about ``axis``;
float for a scalar t, array for an array), ``pivot`` and ``rotation_matrix(t)``. A rotation's
point velocity is omega x r and its acceleration alpha x r + omega x (omega x r), r = x_t - pivot.

Sign of rotations: in 2D a positive angle is counter-clockwise in the (x, y) plane (y up), about
the out-of-plane axis +z. In 3D the rotation axis defaults to the y axis *oriented as -y*, so
that a positive angle turns +x toward +z (up), the same visual sense as 2D when the 2D scene is
the x-z section of the 3D one (right-hand rule about the given axis; pass ``axis=(0, 1, 0)`` for
the opposite sense).

Initial offset: ``transform`` is relative to the reference configuration. A motion whose
displacement or angle at t = 0 is not zero (a sway or roll with a phase and no ramp, a table
whose first value is not 0) moves its points by that offset at t = 0; the solver should build
the geometry in the reference configuration and apply ``transform(x0, 0)`` at the start.
Before t = 0 (before ``start`` for the piston) every motion is at rest at its t = 0 position.

Motions
-------
``PistonSolitary(H, d, g=9.81, axis=0, start=0.0, dim=2, tail="subtract")``
    Goring's solitary-wave piston as in Lu et al. (2016) Eqs. 33-36; see its docstring for the
    velocity derivation and the start-at-rest convention. Attributes ``S`` (stroke, Eq. 34),
    ``T`` (duration, Eq. 35), ``C`` (wave speed sqrt(g(H + d))).
``Sway(amplitude, period, phase=0.0, ramp_periods=2.0, axis=0, dim=2)``
    x(t) = A(t) sin(2 pi t / T + phase), A ramped linearly from 0 to ``amplitude`` over
    ``ramp_periods`` periods.
``Roll(amplitude_deg, period, pivot, phase=0.0, ramp_periods=0.0, axis=None)``
    theta(t) = A(t) sin(2 pi t / T + phase) about ``pivot`` (dim = len(pivot)).
``Table(path_or_arrays, kind="displacement"|"angle", column=None, ...)``
    a recorded series (CSV with a header row), interpolated by a C^2 cubic spline.

``make_motion(spec, dim, base_dir=None)`` builds one from a plain dict (the scene's YAML).
Keys, by ``type`` (required keys marked *, others optional with the default shown):

- ``piston_solitary``: ``depth``* (m); exactly one of ``height_ratio`` (H/d) or ``height``
  (H, m); ``g`` = 9.81; ``axis`` = 0; ``start`` = 0.0 (s); ``tail`` = "subtract" | "keep".
- ``sway``: ``amplitude``* (m), ``period``* (s), ``phase`` = 0.0 (rad),
  ``ramp_periods`` = 2.0, ``axis`` = 0.
- ``roll``: ``amplitude_deg``* (degrees), ``period``* (s), ``pivot``* (list of dim floats),
  ``phase`` = 0.0 (rad), ``ramp_periods`` = 0.0, ``axis`` (3D only: 0/1/2 or a 3-vector;
  default -y as above).
- ``table``: ``file``* (CSV path, relative paths against ``base_dir``), ``kind`` =
  "displacement" | "angle", ``column`` (value column name or index; default: the only column
  besides time, or one named ``value``), ``time_column`` (default ``t``/``time``, else the
  first), ``axis`` (translation: coordinate index, default 0; rotation: as for ``roll``),
  ``pivot`` (required for kind "angle"), ``units`` = "deg" | "rad" (kind "angle", default deg).

Any other key, a missing required key or a bad value raises ValueError naming the key.
"""
from .base import Motion, Rotation, Translation
from .factory import MOTION_KEYS, make_motion
from .harmonic import Roll, Sway
from .piston import PistonSolitary
from .table import Table

__all__ = ["Motion", "Translation", "Rotation", "PistonSolitary", "Sway", "Roll", "Table",
           "make_motion", "MOTION_KEYS"]

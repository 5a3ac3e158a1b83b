"""Harmonic motions with a linear amplitude ramp: sway (a translation) and roll (a rotation)."""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from .base import Rotation, Translation, _finite, _positive, _ramp


# -- harmonic motions ---------------------------------------------------------------------------
class _Harmonic:
    """q(t) = A(t) sin(w t + phase), A(t) = amp * ramp(t), ramp linear over ramp_time.

    q'  = A' s + A w c,   q'' = 2 A' w c - A w^2 s   (A'' = 0 away from the ramp's ends),
    s = sin(w t + phase), c = cos(w t + phase). A' jumps at t = 0 (0 -> amp/ramp_time) and at
    the ramp's end (amp/ramp_time -> 0), so there q' jumps by +-amp s / ramp_time and q'' by
    +-2 amp w c / ramp_time. With phase = 0 and ramp_periods a multiple of 1/2 (the paper's
    sloshing cases: 2) s = 0 at both points: the velocity is continuous and only the
    acceleration jumps (by 2 amp w / ramp_time at t = 0, by -+2 amp w / ramp_time at the
    ramp's end): finite jumps, harmless for a prescribed wall motion. A' is taken
    right-continuous. With no ramp the motion starts impulsively at t = 0 (q(0) = amp
    sin(phase), q'(0) = amp w cos(phase)). For t < 0 it is at rest at q(0).
    """

    def _init_harmonic(self, amp: float, period: float, phase: float, ramp_periods: float):
        self.period = _positive("period", period)
        self.phase = _finite("phase", phase)
        self.ramp_periods = _finite("ramp_periods", ramp_periods)
        if self.ramp_periods < 0:
            raise ValueError(f"ramp_periods must be >= 0, got {ramp_periods}")
        self._amp = amp
        self.omega = 2.0 * math.pi / self.period
        self.ramp_time = self.ramp_periods * self.period

    def _parts(self, t):
        t = np.maximum(np.asarray(t, dtype=np.float64), 0.0)
        r, dr = _ramp(t, self.ramp_time)
        arg = self.omega * t + self.phase
        return self._amp * r, self._amp * dr, np.sin(arg), np.cos(arg)

    def _q(self, t):
        A, _, s, _ = self._parts(t)
        return A * s

    def _dq(self, t):
        A, dA, s, c = self._parts(t)
        return np.where(np.asarray(t) >= 0, dA * s + A * self.omega * c, 0.0)

    def _ddq(self, t):
        A, dA, s, c = self._parts(t)
        w = self.omega
        return np.where(np.asarray(t) >= 0, 2.0 * dA * w * c - A * w * w * s, 0.0)


class Sway(_Harmonic, Translation):
    """Sway x(t) = A(t) sin(2 pi t / period + phase) along ``axis`` (the sloshing tank).

    A(t) rises linearly from 0 to ``amplitude`` over ``ramp_periods`` periods, then stays
    constant (``ramp_periods=0``: no ramp). Derivatives are exact, ramp term included; the
    acceleration jumps at t = 0 and at the end of the ramp, and so does the velocity unless
    phase = 0 and ramp_periods is a multiple of 1/2 (see ``_Harmonic``).
    """

    def __init__(self, amplitude: float, period: float, phase: float = 0.0,
                 ramp_periods: float = 2.0, axis: int = 0, dim: int = 2):
        self.amplitude = _finite("amplitude", amplitude)
        self._init_harmonic(self.amplitude, period, phase, ramp_periods)
        self._init_axis(axis, dim)


class Roll(_Harmonic, Rotation):
    """Roll theta(t) = A(t) sin(2 pi t / period + phase) about ``pivot`` (radians internally).

    ``amplitude_deg`` in degrees; 2D: about the out-of-plane axis (counter-clockwise positive);
    3D: about ``axis`` (default -y, see the module docstring for the sign convention).
    """

    def __init__(self, amplitude_deg: float, period: float, pivot: Sequence[float],
                 phase: float = 0.0, ramp_periods: float = 0.0, axis=None):
        self.amplitude_deg = _finite("amplitude_deg", amplitude_deg)
        self.amplitude = math.radians(self.amplitude_deg)
        self._init_harmonic(self.amplitude, period, phase, ramp_periods)
        self._init_pivot(pivot, axis)

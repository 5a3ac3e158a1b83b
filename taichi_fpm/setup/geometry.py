"""Initial particles from a scene: fluid lattice, wall particles with normals, dummy layers.

Everything here is numpy and runs once, before the time loop; the same code serves 2D and 3D.

Conventions (docs/method.md §3):
- The fluid domain is the container box minus the obstacle boxes.
- Fluid particles fill each fluid block on a lattice of spacing dx, half a spacing in from the
  block's faces (so a block holds exactly its volume).
- Wall particles sit on the wall surface at spacing ~dx, each with the outward unit normal of
  the fluid domain (pointing from fluid into the wall); particles on edges and corners take
  the normalised mean of the faces' normals.
- Dummy particles fill the solid behind walls to a depth >= h0; they count in the
  free-surface kernel sum only.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from ..constants import DUMMY, FLUID, WALL
from ..scene import Scene


@dataclass
class Particles:
    """Initial particle set, ordered fluid, wall, dummy."""
    x: np.ndarray        # (N, dim) positions, m
    kind: np.ndarray     # (N,) FLUID / WALL / DUMMY
    normal: np.ndarray   # (N, dim) outward unit normal for walls, 0 elsewhere
    removed_in_obstacles: int = 0
    anchor: np.ndarray = None  # (N,) for a dummy, the index of the wall particle it backs; -1
    body: np.ndarray = None    # (N,) solid of a wall or dummy: 0 container, b obstacle b; -1


    @property
    def n(self) -> int:
        return len(self.kind)

    def count(self, kind: int) -> int:
        return int(np.count_nonzero(self.kind == kind))


class Geometry:
    """Analytic description of the fluid domain (container minus obstacles)."""

    def __init__(self, scene: Scene):
        self.dim = scene.dimension
        self.lo = np.array(scene.container.lower, float)
        self.hi = np.array(scene.container.upper, float)
        self.open_top = scene.container.open_top
        self.obstacles = [(np.array(b.lower, float), np.array(b.upper, float))
                          for b in scene.obstacles]

    # -- signed distance: positive inside the fluid domain ------------------------------------
    def container_distance(self, x: np.ndarray) -> np.ndarray:
        """Distance to the nearest container wall (negative outside); open top has no wall."""
        top = self.dim - (1 if self.open_top else 0)  # faces that exist on the upper side
        return np.minimum((x - self.lo).min(axis=1), (self.hi - x)[:, :top].min(axis=1))

    @staticmethod
    def box_distance(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Signed distance to a box's surface, positive outside the box (exact box SDF)."""
        c, h = 0.5 * (lo + hi), 0.5 * (hi - lo)
        q = np.abs(x - c) - h
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
        inside = np.minimum(q.max(axis=1), 0.0)
        return outside + inside

    def signed_distance(self, x: np.ndarray) -> np.ndarray:
        d = self.container_distance(x)
        for lo, hi in self.obstacles:
            d = np.minimum(d, self.box_distance(x, lo, hi))
        return d

    def body_of(self, x: np.ndarray, dx: float) -> np.ndarray:
        """The solid each wall or dummy point belongs to: 0 the container, b obstacle b (the
        nearest surface; an obstacle wins within dx/4 of it, so the points under and on the
        edges of an obstacle standing on the floor move with the obstacle)."""
        body = np.zeros(len(x), np.int64)
        best = np.abs(self.container_distance(x))
        for b, (lo, hi) in enumerate(self.obstacles, start=1):
            d = self.box_distance(x, lo, hi)
            mine = (d < 0.25 * dx) | (np.abs(d) < best)
            body[mine] = b
            best = np.where(mine, np.abs(d), best)
        return body

    def solid_faces(self):
        """(origin, extent vectors, normal) of every face that bounds the fluid domain."""
        faces = []
        for axis, side in itertools.product(range(self.dim), (0, 1)):
            if self.open_top and axis == self.dim - 1 and side == 1:
                continue
            faces.append(self._face(self.lo, self.hi, axis, side, sign=+1))
        for lo, hi in self.obstacles:
            for axis, side in itertools.product(range(self.dim), (0, 1)):
                faces.append(self._face(lo, hi, axis, side, sign=-1))
        return faces

    def _face(self, lo, hi, axis, side, sign):
        n = np.zeros(self.dim)
        # Container: fluid inside, so the lower face's normal points -axis.
        # Obstacle: fluid outside, so its lower face's normal points +axis (into the solid).
        n[axis] = (-1.0 if side == 0 else 1.0) * sign
        origin = lo.copy()
        origin[axis] = hi[axis] if side else lo[axis]
        spans = [(a, hi[a] - lo[a]) for a in range(self.dim) if a != axis]
        return origin, spans, n


def _lattice(lo, hi, dx):
    """Cell-centred lattice filling the box [lo, hi]; n per axis = round(extent / dx)."""
    axes = []
    for a, b in zip(lo, hi):
        n = max(int(round((b - a) / dx)), 1)
        step = (b - a) / n
        axes.append(a + (np.arange(n) + 0.5) * step)
    return np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=1)


def _block(b, dx) -> np.ndarray:
    """A fluid block's lattice; with a surface amplitude a, filled up to upper + |a| on the
    same spacing and cut at y = upper + a cos(pi x'/L)."""
    lo, hi = np.array(b.lower, float), np.array(b.upper, float)
    a = getattr(b, "surface_amplitude", 0.0)
    if a == 0.0:
        return _lattice(lo, hi, dx)
    n = max(int(round((hi[-1] - lo[-1]) / dx)), 1)
    step = (hi[-1] - lo[-1]) / n
    top = hi.copy()
    top[-1] += math.ceil(abs(a) / step) * step
    x = _lattice(lo, top, dx)
    eta = hi[-1] + a * np.cos(np.pi * (x[:, 0] - lo[0]) / (hi[0] - lo[0]))
    return x[x[:, -1] < eta]


def _face_points(origin, spans, dx, dim):
    """Points on a face at spacing ~dx including its edges."""
    axes = []
    for a, length in spans:
        n = max(int(round(length / dx)), 1)
        axes.append((a, origin[a] + np.linspace(0.0, length, n + 1)))
    if not axes:
        return origin[None, :].copy()
    grids = np.meshgrid(*[v for _, v in axes], indexing="ij")
    pts = np.repeat(origin[None, :], grids[0].size, axis=0)
    for (a, _), g in zip(axes, grids):
        pts[:, a] = g.ravel()
    return pts


def _merge(points, normals, tol):
    """Merge coincident points (edges, corners): one point, normalised mean normal."""
    key = np.round(points / tol).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.ravel()
    nsum = np.zeros((len(first), points.shape[1]))
    np.add.at(nsum, inverse, normals)
    order = np.argsort(first)  # keep the order of first appearance: deterministic
    pts = points[first][order]
    nrm = nsum[order]
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-300)
    return pts, nrm


def dummy_layer_count(scene: Scene) -> int:
    d = scene.discretisation
    return d.dummy_layers or int(math.ceil(d.support_ratio))


def build_particles(scene: Scene) -> Particles:
    dim, dx = scene.dimension, scene.discretisation.dx
    geo = Geometry(scene)
    tol = 1e-6 * dx

    # Fluid: lattices, minus what lies inside (or within half a spacing of) an obstacle.  The
    # spacing is the block's own (extent / round(extent / dx), a little under dx at times): a
    # block that ends at an obstacle face keeps its first row there, half a spacing off, and
    # does not lose it to rounding (the solitary-wave paddle lost its whole first column, and
    # the gap it left drained into the paddle's foot).
    parts = []
    for b in scene.fluid_blocks:
        pts = _block(b, dx)
        ext = np.array(b.upper, float) - np.array(b.lower, float)
        half = 0.5 * float(np.min(ext / np.maximum(np.round(ext / dx), 1.0)))
        keep = np.ones(len(pts), bool)
        for lo, hi in geo.obstacles:
            keep &= Geometry.box_distance(pts, lo, hi) > half - tol
        parts.append(pts[keep])
    removed = sum(len(_block(b, dx)) for b in scene.fluid_blocks) - sum(map(len, parts))
    fluid = np.concatenate(parts)

    # Walls: points on every face, those inside another solid dropped, coincident ones merged.
    pts, nrms = [], []
    for origin, spans, n in geo.solid_faces():
        p = _face_points(origin, spans, dx, dim)
        pts.append(p)
        nrms.append(np.repeat(n[None, :], len(p), axis=0))
    pts, nrms = np.concatenate(pts), np.concatenate(nrms)
    sd = geo.signed_distance(pts)
    on_surface = np.abs(sd) <= 1e-6 * dx
    # An obstacle face lying on the container wall (an obstacle on the floor) is not wetted:
    # keep a face point only if fluid lies just in front of it (against the face normal),
    # probing a little to either side along the face so that edges and corners count.
    eps = 1e-3 * dx
    wet = np.zeros(len(pts), bool)
    for c in itertools.product((-1.0, 0.0, 1.0), repeat=dim):
        probe = pts - eps * nrms + eps * np.array(c) * (1.0 - np.abs(nrms))
        wet |= geo.signed_distance(probe) > 0.5 * eps
    keep = on_surface & wet
    # Unwetted surface points (the contact plane under an obstacle) lie inside the solid:
    # they become dummies, so the kernel sum sees no hole there; where one coincides with a
    # wetted wall point (the edge of the contact plane) the wall point wins.
    contact_pts = np.zeros((0, dim))
    if np.any(on_surface & ~wet):
        wall_keys = {tuple(k) for k in np.round(pts[keep] / tol).astype(np.int64)}
        c = _merge(pts[on_surface & ~wet], nrms[on_surface & ~wet], tol)[0]
        new = [tuple(k) not in wall_keys for k in np.round(c / tol).astype(np.int64)]
        contact_pts = c[np.array(new, bool)]
    pts, nrms = _merge(pts[keep], nrms[keep], tol)

    # Dummies: lattice points in the solid, from half a spacing to `layers` spacings deep.
    layers = dummy_layer_count(scene)
    depth = layers * dx + tol
    dummies = [contact_pts]
    for i, (lo, hi) in enumerate([(geo.lo - depth, geo.hi + depth)] + geo.obstacles):
        n = np.maximum(np.round((hi - lo) / dx).astype(int), 1)
        axes = [lo[a] + np.arange(n[a] + 1) * ((hi[a] - lo[a]) / n[a]) for a in range(dim)]
        cand = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=1)
        if i == 0:   # behind the container walls
            s = geo.container_distance(cand)
            ok = (s < -0.5 * dx) & (s >= -depth - tol)  # tol: keep the outermost layer
            if geo.open_top:
                ok &= cand[:, -1] <= geo.hi[-1] + tol
        else:        # inside an obstacle, away from the container's own dummies
            s = Geometry.box_distance(cand, lo, hi)
            ok = (s < -0.5 * dx) & (s >= -depth - tol) & \
                (geo.container_distance(cand) > 0.5 * dx)
        dummies.append(cand[ok])
    dummies = np.concatenate(dummies)

    x = np.concatenate([fluid, pts, dummies])
    kind = np.concatenate([np.full(len(fluid), FLUID), np.full(len(pts), WALL),
                           np.full(len(dummies), DUMMY)]).astype(np.int32)
    normal = np.zeros_like(x)
    normal[len(fluid):len(fluid) + len(pts)] = nrms
    anchor = np.full(len(x), -1, np.int64)
    anchor[len(fluid) + len(pts):] = len(fluid) + nearest(dummies, pts)
    body = np.full(len(x), -1, np.int64)
    body[len(fluid):] = geo.body_of(x[len(fluid):], dx)
    return Particles(x=x, kind=kind, normal=normal, removed_in_obstacles=removed,
                     anchor=anchor, body=body)


def nearest(points: np.ndarray, targets: np.ndarray, chunk: int = 2048) -> np.ndarray:
    """Index of the nearest target for every point (chunked brute force; runs once)."""
    out = np.empty(len(points), np.int64)
    t2 = (targets ** 2).sum(1)
    for a in range(0, len(points), chunk):
        p = points[a:a + chunk]
        d = t2[None, :] - 2.0 * p @ targets.T
        out[a:a + chunk] = np.argmin(d, axis=1)
    return out


def fluid_height(scene: Scene) -> float:
    """Height of the initial water (top of the highest fluid block above the container floor)."""
    top = max(b.upper[-1] for b in scene.fluid_blocks)
    return max(top - scene.container.lower[-1], scene.discretisation.dx)

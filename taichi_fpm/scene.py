"""Scene files: YAML -> validated, typed scene objects.

This is the only module that knows the file format.  Every key is declared once, below, with
its type, unit, default and a line of documentation; the parser, the error messages and
``docs/scenes.md`` (``taichi-fpm scene-docs``) are all driven by those declarations.

Bad input never starts a run: it raises :class:`SceneError` naming the file, the key path and
what was expected.
"""
from __future__ import annotations

import difflib
import math
import os
import re
import reprlib
from fractions import Fraction
from dataclasses import MISSING, dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any

import yaml

REQUIRED = MISSING


class SceneError(ValueError):
    """A scene file that cannot be run: the message names file, key path and expectation."""

    def __init__(self, source: str, path: str, message: str):
        self.source, self.path = source, path
        where = f"{source}: {path}" if path else source
        super().__init__(f"{where}: {message}")


def key(default=REQUIRED, *, kind: str, doc: str, unit: str = "", choices=None,
        positive=False, nonneg=False, minimum=None, maximum=None, item=None):
    """Declare a scene key.  ``kind``: float, int, bool, str, vector, vector_list, section, list."""
    meta = dict(kind=kind, doc=doc, unit=unit, choices=choices, positive=positive,
                nonneg=nonneg, minimum=minimum, maximum=maximum, item=item)
    if default is REQUIRED:
        return field(metadata=meta)
    if isinstance(default, type):  # a section class: default-constructed
        return field(default_factory=default, metadata=meta)
    if isinstance(default, (list, dict)):
        return field(default_factory=lambda d=default: _copy(d), metadata=meta)
    return field(default=default, metadata=meta)


def _copy(d):
    import copy
    return copy.deepcopy(d)


# ----------------------------------------------------------------------------- the schema
@dataclass
class Box:
    lower: tuple = key(kind="vector", unit="m", doc="lower corner (x, y[, z])")
    upper: tuple = key(kind="vector", unit="m", doc="upper corner (x, y[, z])")

    def contains(self, other: "Box", tol: float = 0.0) -> bool:
        return all(lo - tol <= olo and ohi <= hi + tol for lo, hi, olo, ohi in
                   zip(self.lower, self.upper, other.lower, other.upper))


@dataclass
class FluidBlock(Box):
    surface_amplitude: float = key(0.0, kind="float", unit="m",
                                   doc="top surface y = upper + a cos(pi x'/L) across the block "
                                       "(x' from its lower x, L its length): the first sloshing "
                                       "mode, for free-oscillation tests; 0 = flat")


@dataclass
class Container(Box):
    open_top: bool = key(True, kind="bool", doc="no wall on the top face (the usual tank)")


@dataclass
class Material:
    density: float = key(1000.0, kind="float", unit="kg/m^3", positive=True,
                         doc="fluid density rho")
    viscosity: float = key(1.0e-3, kind="float", unit="Pa s", nonneg=True,
                           doc="dynamic viscosity mu (0 drops the viscous terms)")


@dataclass
class Discretisation:
    dx: float = key(kind="float", unit="m", positive=True,
                    doc="initial particle spacing (fluid lattice and wall particles)")
    support_ratio: float = key(3.0, kind="float", positive=True,
                               doc="MLS support radius h0 = support_ratio * dx")
    weight: str = key("gaussian", kind="str", choices=("gaussian", "spline4", "bump"),
                      doc="MLS weight: gaussian exp(-6.25 q^2), spline4 (Eq. 17), "
                          "bump (Eq. 16 with q = d/h0)")
    derivatives: str = key("diffuse", kind="str", choices=("diffuse", "full"),
                           doc="diffuse: derivatives of the fitted polynomial at the centre; "
                               "full: MLS derivatives of Eqs. 22-27")
    dummy_layers: int = key(0, kind="int", nonneg=True,
                            doc="layers of dummy particles behind each wall (count in the "
                                "kernel sum only); 0 = enough to reach depth h0")
    wall_basis: str = key("quadratic", kind="str", choices=("quadratic", "linear"),
                          doc="MLS basis at wall particles (their rows need first derivatives)")
    quadratic_margin: float = key(2.0, kind="float", minimum=1.0,
                                  doc="a quadratic fit needs this many times as many points as "
                                      "basis terms; fewer: linear fit (fluid: free surface)")
    wall_pressure: str = key("extrapolated", kind="str", choices=("neumann", "extrapolated"),
                             doc="wall rows: neumann (Eq. 9 with MLS n.grad) or extrapolated "
                                 "from the fluid with grad p = rho (f - a) (Adami et al. 2012)")
    wall_slip: bool = key(True, kind="bool",
                          doc="wall particles carry the tangential velocity of the fluid next "
                              "to them in div u~ (free slip, Eq. 8); false: the wall's own")
    collision: float = key(0.5, kind="float", minimum=0.0, maximum=1.0,
                           doc="fluid pairs closer than this fraction of dx collide "
                               "(restitution 0.2) and are pushed apart; 0 = off")
    collision_passes: int = key(1, kind="int", positive=True, maximum=8,
                                doc="passes of the collision guard a step, each after the "
                                    "penetration guard of the last: a partner pinned to a "
                                    "wall (in a corner) takes none of a pass's push, so one "
                                    "pass leaves the free particle approaching it")
    pivot_tolerance: float = key(0.0, kind="float", minimum=0.0, maximum=0.5,
                                 doc="a Cholesky pivot below this fraction of its diagonal "
                                     "makes the fit fall back (0 = 1e-6 in f64, 1e-4 in f32)")
    wall_guard: float = key(0.5, kind="float", positive=True, maximum=1.0,
                            doc="penetration guard: fluid is kept this fraction of dx from walls "
                                "(0.5: no closer than the initial lattice's first row)")
    max_neighbours: int = key(0, kind="int", nonneg=True,
                              doc="neighbour-list capacity per particle; 0 = estimated from "
                                  "the support ratio")


@dataclass
class FreeSurface:
    beta: float = key(0.97, kind="float", minimum=0.5, maximum=1.0,
                      doc="kernel-sum threshold of Eq. 29: surface if n_i < beta n0")
    asymmetry: float = key(0.07, kind="float", nonneg=True,
                           doc="and |sum w (r_j - r_i)| / (h0 sum w) above this "
                               "(0 disables the asymmetry test)")
    strong_asymmetry: float = key(0.0, kind="float", nonneg=True,
                                  doc="surface whatever n_i if the asymmetry exceeds this, e.g. 0.11 "
                                      "(films on walls); 0 disables")
    sparse: float = key(0.80, kind="float", minimum=0.0, maximum=1.0,
                        doc="surface regardless of asymmetry if n_i < sparse n0 "
                            "(thin sheets, drops)")
    min_support: int = key(0, kind="int", nonneg=True,
                           doc="a fluid particle with fewer usable neighbours (itself "
                               "included) flies ballistically, p = 0")
    cone_angle: float = key(45.0, kind="float", minimum=0.0, maximum=89.0, unit="deg",
                            doc="fluid is also surface if the cone of this half-angle pointing "
                                "away from its neighbours' centroid holds no neighbour within "
                                "h0 (films on walls, whose kernel sum the wall fills); 0 = off")
    cone_directions: str = key("normal", kind="str", choices=("normal", "fluid", "all"),
                               doc="directions of the empty-cone test: normal = -m only; "
                                   "fluid = also away from the fluid neighbours alone (fluid "
                                   "on top of a layer between walls); all = also the 3^d - 1 "
                                   "axis and diagonal directions")
    cone_spray: float = key(0.0, kind="float", minimum=0.0, maximum=1.0,
                            doc="a fluid neighbour whose own kernel sum is below this times n0 "
                                "(a droplet) does not close the empty cone (a jet with spray "
                                "above it); 0 = every neighbour closes it")
    min_wet: int = key(6, kind="int", nonneg=True,
                       doc="a wall particle with fewer fluid neighbours is dry")


@dataclass
class Shifting:
    enabled: bool = key(True, kind="bool", doc="particle shifting (Xu et al. 2009)")
    coefficient: float = key(0.04, kind="float", nonneg=True,
                             doc="C in dr = C U_max dt sum_j (rbar/r_ij)^2 e_ij")
    limit: float = key(0.1, kind="float", positive=True,
                       doc="largest shift per step, as a fraction of dx")
    velocity_filter: float = key(0.1, kind="float", minimum=0.0, maximum=1.0,
                                 doc="XSPH-type velocity filter eps (0 = off)")
    sparse: str = key("skip", kind="str", choices=("correct", "no_correction", "skip"),
                      doc="particles without a quadratic fit (surface, spray): correct = shift "
                          "and Taylor-correct the velocity with their (linear) gradient; "
                          "no_correction = shift only; skip = do not shift them")


@dataclass
class Time:
    end: float = key(1.0, kind="float", unit="s", positive=True, doc="simulated end time")
    cfl: float = key(0.12, kind="float", positive=True, doc="factor of Eq. 30, dt <= cfl h0/U")
    force_factor: float = key(0.24, kind="float", positive=True,
                              doc="factor of Eq. 31, dt <= force_factor sqrt(h0/|f|)")
    cfl_ballistic: float = key(0.5, kind="float", nonneg=True, maximum=1.0,
                               doc="a ballistic particle (no stencil: it flies under gravity "
                                   "alone) limits dt by moving at most this fraction of its "
                                   "clearance (to the nearest fluid or wall particle, less "
                                   "dx/2) a step, never less than cfl h0, instead of Eq. 30; "
                                   "0 = Eq. 30 for it too")
    dt_max: float = key(1.0e-3, kind="float", unit="s", positive=True, doc="largest time step")
    dt_min: float = key(1.0e-7, kind="float", unit="s", positive=True,
                        doc="a step below this stops the run as diverged")


@dataclass
class Solver:
    tolerance: float = key(1.0e-6, kind="float", positive=True,
                           doc="BiCGSTAB stop: relative residual of the row-scaled system")
    max_iterations: int = key(1000, kind="int", positive=True, doc="BiCGSTAB iteration cap")
    clamp_negative: bool = key(False, kind="bool",
                               doc="set negative pressures to zero before the projection")
    check_every: int = key(4, kind="int", positive=True,
                           doc="iterations between convergence checks (host reads)")
    volume_correction: float = key(0.0, kind="float", nonneg=True, maximum=1.0,
                                   doc="density-invariance source in the PPE, c rho/dt^2 (n0 - "
                                       "n_i)/n0 (METHOD.md §4; 0 = off): counters volume drift")
    retries: int = key(3, kind="int", nonneg=True,
                       doc="a step whose pressure solve does not converge is redone with half "
                           "the dt, at most this many times; then the run stops")
    max_speed: float = key(None, kind="float", nonneg=True, unit="m/s",
                           doc="fluid faster than this leaves the flow (kind escaped, frozen, "
                               "logged and counted), so that one kicked particle does not set "
                               "the dt of the whole run; default 10 (sqrt(2 g H) + the walls' "
                               "top speed), H the container height; 0 = never")
    max_too_fast: float = key(0.002, kind="float", nonneg=True, maximum=1.0,
                              doc="more of the fluid than this fraction removed by max_speed "
                                  "over the run is a divergence: the run stops (kicks that "
                                  "repeat are a failing solution, not spray)")


@dataclass
class Motion:
    moves: str = key(kind="str", doc="what moves: 'tank' (the container with every obstacle) or "
                                     "'obstacle N' (N counts from 0 in the obstacles list)")
    type: str = key(kind="str", choices=("piston_solitary", "sway", "roll", "table"),
                    doc="piston_solitary: Goring's solitary-wave paddle (Eqs. 32-36); sway: "
                        "A(t) sin(2 pi t/T + phase) with A ramped up linearly; roll: an angle "
                        "A(t) sin(2 pi t/T + phase) about a pivot; table: a displacement or "
                        "angle time series from a CSV file")
    axis: int = key(0, kind="int", nonneg=True,
                    doc="piston_solitary, sway, table of displacements: direction of the "
                        "motion (0 = x)")
    height_ratio: float = key(None, kind="float", positive=True,
                              doc="piston_solitary: wave height over depth, H/d")
    depth: float = key(None, kind="float", positive=True, unit="m",
                       doc="piston_solitary: still-water depth d")
    amplitude: float = key(None, kind="float", unit="m", doc="sway: amplitude A_max")
    amplitude_deg: float = key(None, kind="float", unit="deg",
                               doc="roll: angle amplitude (2D: counter-clockwise positive)")
    period: float = key(None, kind="float", positive=True, unit="s",
                        doc="sway, roll: period T")
    phase: float = key(0.0, kind="float", unit="rad",
                       doc="sway, roll: phase (a motion must start at its reference "
                           "position, so a phase needs ramp_periods > 0)")
    ramp_periods: float = key(2.0, kind="float", nonneg=True,
                              doc="sway, roll: periods over which the amplitude ramps up from 0")
    pivot: tuple = key(None, kind="vector", unit="m",
                       doc="roll, table of angles: the point the body turns about (it moves "
                           "with any translation of the same body)")
    rotation_axis: tuple = key(None, kind="vector",
                               doc="roll, table of angles, 3D only: the axis turned about "
                                   "(right-hand rule); default -y, so that a positive angle "
                                   "lifts +x as in 2D")
    kind: str = key("displacement", kind="str", choices=("displacement", "angle"),
                    doc="table: what the value column holds (an angle in degrees needs pivot)")
    start: float = key(0.0, kind="float", nonneg=True, unit="s",
                       doc="piston_solitary: time the paddle starts")
    file: str = key(None, kind="str", doc="table: CSV file (columns t, value; a header row), "
                                          "relative to the scene file")


@dataclass
class Camera:
    position: tuple = key(None, kind="vector", unit="m",
                          doc="3D scenes: where the camera is; default: in front of the tank, to "
                              "the right and above, far enough to frame it")
    target: tuple = key(None, kind="vector", unit="m",
                        doc="3D scenes: the point looked at; default: the container centre")
    fov: float = key(35.0, kind="float", unit="deg", positive=True, maximum=170.0,
                     doc="vertical field of view")


@dataclass
class Output:
    fps: float = key(30.0, kind="float", positive=True, unit="1/s",
                     doc="frames per simulated second (video and probes)")
    probe_fps: float = key(300.0, kind="float", positive=True, unit="1/s",
                           doc="probe rows per simulated second (at least fps)")
    colour_by: str = key("speed", kind="str", choices=("speed", "pressure"),
                         doc="field that colours particles in frames")
    stills: list = key([], kind="list", item="float", unit="s",
                       doc="simulated times at which PNG stills are written")
    video: bool = key(True, kind="bool", doc="write an MP4 of the run")
    resolution: tuple = key((1280, 720), kind="vector", item="int", unit="px",
                            doc="frame size (width, height)")
    camera: Camera = key(Camera, kind="section", doc="the view of 3D frames (2D ignores it)")
    gauges: list = key([], kind="list", item="float", unit="m",
                       doc="wave gauges at these x (in the tank's frame): free-surface elevation "
                           "of the connected water above the floor, probe columns gauge_<x>")
    runup: bool = key(False, kind="bool",
                      doc="run-up probe: the highest point of the connected water at the +x "
                          "wall, above the floor (probe column runup)")
    pressure_points: list = key([], kind="list", item="vector", unit="m",
                                doc="points (in the tank's frame) where the pressure is probed "
                                    "by an MLS fit, probe columns p_0, p_1, ...")
    fields: list = key([], kind="list", item="str", choices=("vtk", "npz"),
                       doc="per-frame particle data written every 1/fps: vtk (a .vtu per frame "
                           "and a .pvd index for ParaView), npz (compressed numpy)")
    checkpoint_interval: float = key(0.1, kind="float", nonneg=True, unit="s",
                                     doc="simulated time between checkpoints (the full state, "
                                         "for --resume); 0: only at the end and on Ctrl-C")


@dataclass
class Scene:
    name: str = key(kind="str", doc="run name; the run folder is renders/<name>")
    dimension: int = key(kind="int", choices=(2, 3), doc="2 or 3")
    container: Container = key(kind="section", doc="the tank: an axis-aligned box")
    fluid_blocks: list = key(kind="list", item=FluidBlock,
                             doc="boxes filled with fluid on a lattice")
    discretisation: Discretisation = key(kind="section", doc="particles and stencils")
    gravity: tuple = key(None, kind="vector", unit="m/s^2",
                         doc="body force f; default (0, -9.81) in 2D, (0, 0, -9.81) in 3D")
    material: Material = key(Material, kind="section", doc="fluid properties")
    obstacles: list = key([], kind="list", item=Box, doc="solid boxes inside the tank")
    motions: list = key([], kind="list", item=Motion,
                        doc="prescribed rigid motions of the tank or of obstacles (paper §3.2-3.3)")
    free_surface: FreeSurface = key(FreeSurface, kind="section", doc="free-surface detection")
    shifting: Shifting = key(Shifting, kind="section", doc="particle shifting (METHOD.md §4)")
    time: Time = key(Time, kind="section", doc="time stepping")
    solver: Solver = key(Solver, kind="section", doc="pressure solve")
    output: Output = key(Output, kind="section", doc="what a run writes")
    precision: str = key("f64", kind="str", choices=("f32", "f64"), doc="floating-point precision")

    source: str = field(default="<scene>", metadata=dict(kind="internal"))

    @property
    def h0(self) -> float:
        return self.discretisation.support_ratio * self.discretisation.dx


# ----------------------------------------------------------------------------- parsing
# Smallest support ratio that still leaves a quadratic fit enough lattice neighbours with a
# margin (6 or 10 basis terms need well over 6 or 10 points: the (+-1, +-1) diagonal ring at
# ratio sqrt(2) is the first that makes the 2D moment matrix non-singular).
MIN_SUPPORT_RATIO = {2: 2.0, 3: 1.8}
MAX_PARTICLES = 50_000_000
INT_LIMIT = 2**31 - 1        # integer keys end up in i32 Taichi fields
MAX_RESOLUTION = 16384       # px per side of a frame
MIN_RESOLUTION = (160, 120)  # smaller frames have no room for the axis labels (render.py)
MEMORY_FRACTION = 0.8        # refuse a scene whose fields need more of the available memory
MAX_SCENE_BYTES = 64 << 10   # a scene is a page of text (shipped: < 1 KiB); PyYAML reads ~100 KiB/s
MAX_OBSTACLES = 8            # the fields hold this many obstacle boxes (fields.max_obstacles)
MAX_DEPTH = 32               # nesting levels in a scene file (a scene needs 4)
MAX_MERGED = 10_000          # key/value pairs that YAML merge keys (<<) may copy in all


def _expect(src, path, msg):
    raise SceneError(src, path, msg)


def _number(v, src, path, kind, meta):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        _expect(src, path, f"expected a number{_unit(meta)}, got {_show(v)}")
    if kind == "int":
        if isinstance(v, float) and not v.is_integer():
            _expect(src, path, f"expected an integer, got {v!r}")
        v = int(v)
        if not -INT_LIMIT <= v <= INT_LIMIT:
            _expect(src, path, f"{_short(v)} is out of range (at most {INT_LIMIT:,} in size)")
    else:
        try:
            v = float(v)
        except OverflowError:  # an int beyond the float range, e.g. 10**400
            _expect(src, path, f"expected a finite number{_unit(meta)}, got {_short(v)}")
        if not math.isfinite(v):
            _expect(src, path, f"expected a finite number{_unit(meta)}, got {v!r}")
    if meta.get("positive") and not v > 0:
        _expect(src, path, f"must be positive, got {v!r}")
    if meta.get("nonneg") and v < 0:
        _expect(src, path, f"must not be negative, got {v!r}")
    if meta.get("minimum") is not None and v < meta["minimum"]:
        _expect(src, path, f"must be >= {meta['minimum']}, got {v!r}")
    if meta.get("maximum") is not None and v > meta["maximum"]:
        _expect(src, path, f"must be <= {meta['maximum']}, got {v!r}")
    return v


def _unit(meta):
    return f" in {meta['unit']}" if meta.get("unit") else ""


_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxstring, _REPR.maxother = 3, 60, 60
_REPR.maxlist = _REPR.maxtuple = _REPR.maxdict = _REPR.maxset = 6


def _short(v) -> str:
    """A bounded repr of user input: a few items, a few levels, never the whole structure
    (an alias bomb shares its lists: the full repr would be exponentially long)."""
    if isinstance(v, int) and not isinstance(v, bool) and v.bit_length() > 64:
        return f"an integer of {len(str(abs(v)))} digits" if v.bit_length() < 14000 else \
            "an integer of more than 4000 digits"
    try:
        s = _REPR.repr(v)
    except (ValueError, RecursionError):
        s = "..."
    return s if len(s) <= 80 else s[:77] + "..."


def _show(v):
    return f"{type(v).__name__} {_short(v)}"


def _value(v, src, path, meta, dim):
    kind = meta["kind"]
    if kind in ("float", "int"):
        v = _number(v, src, path, kind, meta)
    elif kind == "bool":
        if not isinstance(v, bool):
            _expect(src, path, f"expected true or false, got {_show(v)}")
    elif kind == "str":
        if not isinstance(v, str):
            _expect(src, path, f"expected a string, got {_show(v)}")
    elif kind == "vector":
        item = meta.get("item") or "float"
        if not isinstance(v, (list, tuple)):
            _expect(src, path, f"expected a list of {dim or 'n'} numbers{_unit(meta)}, "
                               f"got {_show(v)}")
        v = tuple(_number(x, src, f"{path}[{i}]", item, {}) for i, x in enumerate(v))
        if item == "float" and dim is not None and len(v) != dim:
            _expect(src, path, f"has {len(v)} components but dimension is {dim}")
    elif kind == "list":
        if not isinstance(v, list):
            _expect(src, path, f"expected a list, got {_show(v)}")
        item = meta["item"]
        if is_dataclass(item):
            v = [_section(item, x, src, f"{path}[{i}]", dim) for i, x in enumerate(v)]
        elif item == "vector":
            v = [_value(x, src, f"{path}[{i}]", dict(kind="vector", unit=meta.get("unit")), dim)
                 for i, x in enumerate(v)]
        elif item == "str":
            v = [_value(x, src, f"{path}[{i}]", dict(kind="str", choices=meta["choices"]), dim)
                 for i, x in enumerate(v)]
            if len(set(v)) != len(v):
                _expect(src, path, f"lists {_short(v)} with repeats")
            return v
        else:
            v = [_number(x, src, f"{path}[{i}]", item, meta) for i, x in enumerate(v)]
    elif kind == "section":
        raise AssertionError("sections are parsed by _section")
    if meta.get("choices") is not None and v not in meta["choices"]:
        choices = ", ".join(str(c) for c in meta["choices"])
        _expect(src, path, f"expected one of {choices}, got {_short(v)}")
    return v


def _section(cls, data, src, path, dim):
    if not isinstance(data, dict):
        _expect(src, path or "(top level)", f"expected a mapping of keys, got {_show(data)}")
    known = {f.name: f for f in fields(cls) if f.metadata.get("kind") != "internal"}
    for k in data:
        if not isinstance(k, str):
            _expect(src, _join(path, _short(k)), f"keys must be strings, got {_show(k)}")
        if k not in known:
            near = difflib.get_close_matches(k, known, n=1, cutoff=0.5) if len(k) < 100 else []
            hint = f" (did you mean '{near[0]}'?)" if near else \
                f" (valid keys: {', '.join(known)})"
            shown = k if len(k) <= 60 and k.isprintable() else _short(k)
            _expect(src, _join(path, shown), f"unknown key{hint}")
    out = {}
    for name, f in known.items():
        p = _join(path, name)
        meta = f.metadata
        if name not in data or data[name] is None:
            if f.default is MISSING and f.default_factory is MISSING:
                _expect(src, p, f"missing key: {meta['doc']}")
            continue
        v = data[name]
        if meta["kind"] == "section":
            out[name] = _section(_cls(cls, name), v, src, p, dim)
        else:
            out[name] = _value(v, src, p, meta, dim)
    return cls(**out)


def _cls(owner, name):
    return {"container": Container, "discretisation": Discretisation, "material": Material,
            "free_surface": FreeSurface, "shifting": Shifting, "time": Time, "solver": Solver,
            "output": Output, "camera": Camera}[name]


def _join(path, name):
    return f"{path}.{name}" if path else name


def parse_scene(data: Any, source: str = "<scene>") -> Scene:
    """Validate a mapping (as read from YAML) into a :class:`Scene`."""
    if not isinstance(data, dict):
        raise SceneError(source, "", f"expected a mapping at the top level, got {_show(data)}")
    dim = data.get("dimension")
    if "dimension" not in data:  # a misspelt 'dimension' is an unknown key, not a missing one
        near = difflib.get_close_matches(
            "dimension", [k for k in data if isinstance(k, str) and len(k) < 100],
            n=1, cutoff=0.75)
        if near:
            raise SceneError(source, near[0], "unknown key (did you mean 'dimension'?)")
    if dim not in (2, 3) or isinstance(dim, bool):
        if "dimension" not in data:
            raise SceneError(source, "dimension", "missing key: 2 or 3")
        raise SceneError(source, "dimension", f"expected 2 or 3, got {_short(dim)}")
    dim = int(dim)  # 2.0 is 2
    scene = _section(Scene, data, source, "", dim)
    scene.source = source
    if scene.gravity is None:
        scene.gravity = (0.0, -9.81) if dim == 2 else (0.0, 0.0, -9.81)
    _check_consistency(scene)
    return scene


def _check_box(src, path, box: Box):
    for i, (lo, hi) in enumerate(zip(box.lower, box.upper)):
        if not hi > lo:
            raise SceneError(src, path, f"upper[{i}] = {hi} must exceed lower[{i}] = {lo}")


_NAME_BAD = re.compile(r"[/\\\x00-\x1f\x7f]")


def _check_name(src, name: str):
    # the run folder is renders/<name>: a name must not lead out of it
    if not name.strip() or name in (".", "..") or _NAME_BAD.search(name) or len(name) > 200:
        raise SceneError(src, "name", f"{_short(name)} cannot name a run folder: expected a "
                                      f"non-empty name without slashes or control characters, "
                                      f"not '.' or '..', at most 200 characters")


def _check_consistency(s: Scene):
    src, d = s.source, s.discretisation
    _check_name(src, s.name)
    _check_box(src, "container", s.container)
    for i, (lo, hi) in enumerate(zip(s.container.lower, s.container.upper)):
        if not math.isfinite(hi - lo):
            raise SceneError(src, "container", f"spans more than {hi - lo} m along axis {i}")
    if not s.fluid_blocks:
        raise SceneError(src, "fluid_blocks", "expected at least one fluid block")
    for i, m in enumerate(s.motions):
        from .bodies import build_motion        # numpy only: no Taichi
        try:
            build_motion(m, s)
        except (ValueError, OSError) as e:
            raise SceneError(src, f"motions[{i}]", str(e)) from None
    if s.motions:
        from .bodies import scene_motions
        try:
            scene_motions(s)
        except ValueError as e:
            raise SceneError(src, "motions", str(e)) from None
    cam = s.output.camera
    if cam.position is not None and cam.target is not None and \
            math.dist(cam.position, cam.target) == 0.0:
        raise SceneError(src, "output.camera.position", "must differ from output.camera.target")
    tol = 1e-9 * max(abs(v) for v in s.container.upper + s.container.lower) + 1e-12
    for i, b in enumerate(s.fluid_blocks):
        _check_box(src, f"fluid_blocks[{i}]", b)
        if abs(b.surface_amplitude) >= b.upper[-1] - b.lower[-1]:
            raise SceneError(src, f"fluid_blocks[{i}].surface_amplitude",
                             "must be smaller than the block's height")
        if not s.container.contains(b, tol):
            raise SceneError(src, f"fluid_blocks[{i}]",
                             f"box {b.lower}..{b.upper} lies outside the container "
                             f"{s.container.lower}..{s.container.upper}")
    if len(s.obstacles) > MAX_OBSTACLES:
        raise SceneError(src, "obstacles", f"has {len(s.obstacles)} boxes; at most "
                                           f"{MAX_OBSTACLES} are supported")
    for i, b in enumerate(s.obstacles):
        _check_box(src, f"obstacles[{i}]", b)
        if not s.container.contains(b, tol):
            raise SceneError(src, f"obstacles[{i}]", "obstacle lies outside the container")
    rmin = MIN_SUPPORT_RATIO[s.dimension]
    if d.support_ratio < rmin:
        raise SceneError(src, "discretisation.support_ratio",
                         f"{d.support_ratio} is too small to carry a quadratic fit in "
                         f"{s.dimension}D: need at least {rmin}")
    size = [hi - lo for lo, hi in zip(s.container.lower, s.container.upper)]
    if d.dx > 0.25 * min(size):
        raise SceneError(src, "discretisation.dx",
                         f"{d.dx} m is too coarse for a container of {min(size)} m "
                         f"(need at least 4 particles across)")
    estimate = estimate_particles(s)
    if estimate > MAX_PARTICLES:
        raise SceneError(src, "discretisation.dx",
                         f"asks for about {_count(estimate)} particles (limit {MAX_PARTICLES:,})")
    _check_memory(s, estimate)
    if s.time.dt_min >= s.time.dt_max:
        raise SceneError(src, "time.dt_min", "must be smaller than time.dt_max")
    res = s.output.resolution
    if len(res) != 2 or not (MIN_RESOLUTION[0] <= res[0] <= MAX_RESOLUTION and
                             MIN_RESOLUTION[1] <= res[1] <= MAX_RESOLUTION):
        raise SceneError(src, "output.resolution",
                         f"expected (width, height) from {MIN_RESOLUTION[0]} x "
                         f"{MIN_RESOLUTION[1]} to {MAX_RESOLUTION} x {MAX_RESOLUTION} px, "
                         f"got {_short(res)}")


def _count(n: int) -> str:
    if n < 10**15:
        return f"{n:,}"
    digits = len(str(n))
    return f"{int(str(n)[:3]) / 100:.2f}e{digits - 1}"


def _cells(lo: float, hi: float, dx: float) -> int:
    """Lattice points on [lo, hi] at spacing dx (exact when the quotient overflows)."""
    q = (hi - lo) / dx
    return (int(q) if math.isfinite(q) else int(Fraction(hi - lo) / Fraction(dx))) + 1


def estimate_particles(s: Scene) -> int:
    """Upper estimate of fluid + wall + dummy particles, before anything is allocated."""
    dx = s.discretisation.dx
    fluid = sum(math.prod(_cells(lo, hi, dx) for lo, hi in zip(b.lower, b.upper))
                for b in s.fluid_blocks)
    layers = 1 + (s.discretisation.dummy_layers or math.ceil(s.discretisation.support_ratio))
    shell = math.prod(_cells(lo, hi, dx) + 2 * layers
                      for lo, hi in zip(s.container.lower, s.container.upper)) - \
        math.prod(_cells(lo, hi, dx) for lo, hi in zip(s.container.lower, s.container.upper))
    obst = sum(math.prod(_cells(lo, hi, dx) for lo, hi in zip(b.lower, b.upper))
               for b in s.obstacles)
    return fluid + max(shell, 0) + obst


# ----------------------------------------------------------------------------- memory
def default_capacity(dim: int, support_ratio: float) -> int:
    """Neighbour-list capacity: 1.6x the lattice count inside the support, plus a margin.
    Defined here (no Taichi) for the memory estimate; fields.py sizes the lists with it."""
    r = support_ratio
    ball = math.pi * r * r if dim == 2 else 4.0 / 3.0 * math.pi * r ** 3
    return int(math.ceil(1.6 * ball)) + 8 if ball < 1e18 else 10**18


def bytes_per_particle(dim: int, max_neighbours: int, precision: str = "f64") -> int:
    """Bytes that ``fields.Fields`` (and the cell list) allocate per particle of capacity.

    F = 8 (f64) or 4 (f32) bytes per float, I = 4 per i32, K = neighbour capacity, d = dim,
    nb = 6 (2D) or 10 (3D) quadratic basis terms:

    ======================  ===========================  ================================
    field                   per particle                 2D f64, K = 54 (ratio 3)
    ======================  ===========================  ================================
    state scratch backup    3 x ((3d + 1) F + 4 I)       3 x (56 + 16) = 216
      (Particle: x v normal p, kind id anchor body)
    index_of nnbr active    9 I                          36
    stencil n_usable row
    surface; cell_id perm
      (neighbours.py)
    nbr                     K I                          216
    c_grad, c_lap, c_row    (d + 2) K F                  1728
    mls_L g0 H m            (nb^2 + 2 nb + d nb) F       (36 + 12 + 12) x 8 = 480
    rhs sol, 6 Krylov       8 F                          64
    u_tilde grad_n shift    (3 d + 1) F                  56
      nsum
    ======================  ===========================  ================================

    2D f64 at ratio 3: 2796 bytes; 3D f64 at ratio 3 (K = 189): 9984 bytes.  Plus, per
    particle, 32 bytes per 64 of the block partial sums, added by :func:`estimate_memory`.
    """
    F, I, K, d = (8 if precision == "f64" else 4), 4, max_neighbours, dim
    nb = 6 if dim == 2 else 10
    struct = (3 * d + 1) * F + 4 * I
    return (3 * struct + 9 * I + K * I + (d + 2) * K * F + (nb * nb + 2 * nb + d * nb) * F
            + 8 * F + (3 * d + 1) * F)


def estimate_memory(s: Scene, particles: int | None = None) -> int:
    """Bytes the fields of a run of ``s`` will take, from the particle estimate.

    Per-particle fields (:func:`bytes_per_particle`) times the particle estimate, plus the
    block partial sums (4 f64 per 64 particles) and the cell list (3 i32 per cell over the
    container, its dummy layers and, for an open top, three heights of headroom).
    """
    d = s.discretisation
    n = estimate_particles(s) if particles is None else particles
    k = d.max_neighbours or default_capacity(s.dimension, d.support_ratio)
    total = n * bytes_per_particle(s.dimension, k, s.precision) + (n // 64 + 1) * 4 * 8
    h0 = d.support_ratio * d.dx * (1.0 + 1e-6)
    depth = ((d.dummy_layers or math.ceil(d.support_ratio)) + 2) * d.dx
    cells = 1
    for i, (lo, hi) in enumerate(zip(s.container.lower, s.container.upper)):
        lo, hi = lo - depth, hi + depth + (3.0 * (hi - lo) if s.container.open_top and
                                            i == s.dimension - 1 else 0.0)
        q = (hi - lo) / h0
        cells *= (int(q) if math.isfinite(q) else 10**308) + 1
    return total + 3 * 4 * (cells + 1)


def available_memory() -> int | None:
    """Bytes of memory available to a run now (Linux MemAvailable, else the physical memory),
    or None if unknown.  Tests monkeypatch this."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, ValueError, OSError):
        return None


def _gib(b: int) -> str:
    if b < 2**30:
        return f"{b / 2**20:,.1f} MiB"
    return f"{b / 2**30:,.1f} GiB" if b < 2**30 * 10**15 else f"{_count(b // 2**30)} GiB"


def _check_memory(s: Scene, particles: int):
    avail = available_memory()
    if not avail or avail <= 0:
        return
    need = estimate_memory(s, particles)
    if need > MEMORY_FRACTION * avail:
        k = s.discretisation.max_neighbours or default_capacity(s.dimension,
                                                                s.discretisation.support_ratio)
        raise SceneError(s.source, "discretisation.dx",
                         f"asks for about {_count(particles)} particles needing about "
                         f"{_gib(need)} ({bytes_per_particle(s.dimension, k, s.precision):,} "
                         f"bytes each, {k} neighbours, {s.precision}); this machine has "
                         f"{_gib(avail)} available (a run may use "
                         f"{MEMORY_FRACTION:.0%}): use a larger dx")


class _Loader(yaml.SafeLoader):
    """Safe loading (tags never construct objects) that also reads ``1e-3`` as a float.

    PyYAML follows YAML 1.1, where a float needs a dot (``1.0e-3``); ``1e-3`` would be a string.
    Hostile input is bounded: nesting deeper than MAX_DEPTH levels is refused before Python's
    recursion limit is reached, and merge keys (``<<: [*a, *a, ...]``, which copy key/value
    pairs and so can grow exponentially, a "billion laughs") may copy MAX_MERGED pairs in all.
    Plain aliases are shared, not copied, and everything that shows a value in a message
    bounds its length (``_short``).
    """

    def __init__(self, stream):
        super().__init__(stream)
        self._depth, self._merged = 0, 0

    def compose_node(self, parent, index):
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                raise yaml.composer.ComposerError(
                    None, None, f"nested more than {MAX_DEPTH} levels deep",
                    self.peek_event().start_mark)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def flatten_mapping(self, node):
        # SafeConstructor.flatten_mapping, counting the pairs that merges copy
        merge, index = [], 0
        while index < len(node.value):
            key_node, value_node = node.value[index]
            if key_node.tag == "tag:yaml.org,2002:merge":
                del node.value[index]
                subs = value_node.value if isinstance(value_node, yaml.SequenceNode) else \
                    [value_node]
                if not isinstance(value_node, (yaml.MappingNode, yaml.SequenceNode)) or \
                        not all(isinstance(m, yaml.MappingNode) for m in subs):
                    raise yaml.constructor.ConstructorError(
                        "while constructing a mapping", node.start_mark,
                        "expected a mapping or list of mappings for merging",
                        value_node.start_mark)
                for m in subs:
                    self.flatten_mapping(m)
                for m in reversed(subs):
                    self._merged += len(m.value)
                    if self._merged > MAX_MERGED:
                        raise yaml.constructor.ConstructorError(
                            "while constructing a mapping", node.start_mark,
                            f"merge keys (<<) copy more than {MAX_MERGED:,} entries",
                            value_node.start_mark)
                    merge.extend(m.value)
            elif key_node.tag == "tag:yaml.org,2002:value":
                key_node.tag = "tag:yaml.org,2002:str"
                index += 1
            else:
                index += 1
        if merge:
            node.value = merge + node.value


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"), list("-+0123456789"))


class _BadYAML(Exception):
    def __init__(self, message):
        super().__init__(message)
        self.message = message


def _yaml(text):
    """Parse YAML text safely; any failure is a :class:`_BadYAML` with a one-line reason."""
    try:
        return yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(e, "problem", None) or e
        raise _BadYAML(f"not valid YAML{where}: {problem}") from None
    except RecursionError:  # a backstop: compose_node bounds the depth first
        raise _BadYAML(f"not valid YAML: nested more than {MAX_DEPTH} levels deep") from None
    except (ValueError, KeyError, TypeError, AttributeError, IndexError, OverflowError) as e:
        # PyYAML's constructors let these out: !!bool maybe (KeyError), !!int 12x and an
        # integer of more than 4300 digits (ValueError), !!timestamp 2001-99 (ValueError) ...
        raise _BadYAML(f"not valid YAML: cannot read a value "
                       f"({type(e).__name__}: {_short(str(e))})") from None


def load_scene(path: str | Path, overrides: list[str] | None = None) -> Scene:
    """Read and validate a YAML scene file; ``overrides`` are ``key.path=value`` strings."""
    path = Path(path)
    src = str(path)
    try:
        with open(path, "rb") as f:  # bounded: /dev/zero or a log file is not a scene
            raw = f.read(MAX_SCENE_BYTES + 1)
    except OSError as e:
        raise SceneError(src, "", f"cannot read scene file: {e.strerror or e}") from None
    if len(raw) > MAX_SCENE_BYTES:
        raise SceneError(src, "", f"cannot read scene file: larger than "
                                  f"{MAX_SCENE_BYTES:,} bytes; a scene is a short text file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise SceneError(src, "", f"cannot read scene file: not UTF-8 text "
                                  f"(byte {e.start})") from None
    text = text.replace("\r\n", "\n")  # what read_text did (universal newlines)
    try:
        data = _yaml(text)  # safe: tags never construct objects
    except _BadYAML as e:
        raise SceneError(src, "", e.message) from None
    for ov in overrides or []:
        data = apply_override(data, ov, src)
    return parse_scene(data, src)


def apply_override(data, text: str, source: str):
    """Apply ``a.b.c=value`` (value parsed as YAML) to the raw mapping."""
    if "=" not in text:
        raise SceneError(source, text, "an override must look like key.path=value")
    path, raw = text.split("=", 1)
    try:
        value = _yaml(raw)
    except _BadYAML as e:
        raise SceneError(source, path, f"override value {_short(raw)} is {e.message}") from None
    if not isinstance(data, dict):
        raise SceneError(source, "", "expected a mapping at the top level")
    # a.b[2].c: a name, optionally indexing into a list (fluid_blocks[0], motions[1])
    steps = []
    for part in path.split("."):
        m = re.fullmatch(r"([A-Za-z_][A-Za-z0-9_]*)((?:\[\d{1,6}\])*)", part)
        if not m:
            raise SceneError(source, path, "an override key looks like a.b.c or a[0].b")
        steps.append(m.group(1))
        steps += [int(k) for k in re.findall(r"\[(\d+)\]", m.group(2))]
    node, done = data, ""
    for i, step in enumerate(steps):
        last = i == len(steps) - 1
        done = f"{done}[{step}]" if isinstance(step, int) else _join(done, step)
        if isinstance(step, int):
            if not isinstance(node, list) or step >= len(node):
                raise SceneError(source, done, f"no such list entry "
                                 f"({len(node) if isinstance(node, list) else 0} there)")
        elif not isinstance(node, dict):
            raise SceneError(source, done, "is not a section")
        if last:
            node[step] = value
        else:
            nxt = node[step] if isinstance(step, int) else node.get(step)
            if nxt is None:
                nxt = node[step] = {} if not isinstance(steps[i + 1], int) else []
            node = nxt
    return data


def key_default(path: str):
    """The default of a plain scene key given by its dotted path (``solver.clamp_negative``);
    REQUIRED for a required key, a section, a list, or a path that names no key."""
    cls, parts = Scene, path.split(".")
    for i, name in enumerate(parts):
        f = {x.name: x for x in fields(cls)}.get(name)
        if f is None:
            return REQUIRED
        if f.metadata.get("kind") == "section":
            if i == len(parts) - 1:
                return REQUIRED
            cls = _cls(cls, name)
            continue
        return f.default if i == len(parts) - 1 else REQUIRED
    return REQUIRED


# ----------------------------------------------------------------------------- documentation
def _doc_rows(cls, prefix, rows):
    for f in fields(cls):
        meta = f.metadata
        if meta.get("kind") == "internal":
            continue
        name = _join(prefix, f.name)
        if meta["kind"] == "section":
            rows.append((name, "section", "", "", meta["doc"]))
            _doc_rows(_cls(cls, f.name), name, rows)
            continue
        if f.default is not MISSING:
            default = "none" if f.default is None else repr(f.default)
        elif f.default_factory is not MISSING:
            default = repr(f.default_factory())
            if is_dataclass(f.default_factory()):
                default = "(defaults)"
        else:
            default = "**required**"
        kind = meta["kind"]
        if meta.get("choices"):
            kind += ": " + " \\| ".join(str(c) for c in meta["choices"])
        item = meta.get("item")
        if kind == "list" and is_dataclass(item):
            kind = "list of boxes" if issubclass(item, Box) else "list of sections"
        rows.append((name, kind, meta.get("unit", ""), default, meta["doc"]))
        if kind == "list of boxes" or kind == "list of sections":
            _doc_rows(item, name + "[]", rows)


def scene_docs() -> str:
    rows: list = []
    _doc_rows(Scene, "", rows)
    out = ["| key | type | unit | default | meaning |", "|---|---|---|---|---|"]
    out += [f"| `{k}` | {t} | {u} | {d} | {m.replace('|', chr(92) + '|')} |"
            for k, t, u, d, m in rows]
    return "\n".join(out) + "\n"

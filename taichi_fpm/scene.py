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
import re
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
    cone_directions: str = key("normal", kind="str", choices=("normal", "all"),
                               doc="directions of the empty-cone test: normal = -m only; all = "
                                   "also the 3^d - 1 axis and diagonal directions")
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
    fluid_blocks: list = key(kind="list", item=Box, doc="boxes filled with fluid on a lattice")
    discretisation: Discretisation = key(kind="section", doc="particles and stencils")
    gravity: tuple = key(None, kind="vector", unit="m/s^2",
                         doc="body force f; default (0, -9.81) in 2D, (0, 0, -9.81) in 3D")
    material: Material = key(Material, kind="section", doc="fluid properties")
    obstacles: list = key([], kind="list", item=Box, doc="solid boxes inside the tank")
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


def _expect(src, path, msg):
    raise SceneError(src, path, msg)


def _number(v, src, path, kind, meta):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        _expect(src, path, f"expected a number{_unit(meta)}, got {_show(v)}")
    if kind == "int":
        if isinstance(v, float) and not v.is_integer():
            _expect(src, path, f"expected an integer, got {v!r}")
        v = int(v)
    else:
        v = float(v)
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


def _show(v):
    s = repr(v)
    return f"{type(v).__name__} {s[:60]}{'...' if len(s) > 60 else ''}"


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
        elif item == "str":
            v = [_value(x, src, f"{path}[{i}]", dict(kind="str", choices=meta["choices"]), dim)
                 for i, x in enumerate(v)]
            if len(set(v)) != len(v):
                _expect(src, path, f"lists {v} with repeats")
            return v
        else:
            v = [_number(x, src, f"{path}[{i}]", item, meta) for i, x in enumerate(v)]
    elif kind == "section":
        raise AssertionError("sections are parsed by _section")
    if meta.get("choices") is not None and v not in meta["choices"]:
        choices = ", ".join(str(c) for c in meta["choices"])
        _expect(src, path, f"expected one of {choices}, got {v!r}")
    return v


def _section(cls, data, src, path, dim):
    if not isinstance(data, dict):
        _expect(src, path or "(top level)", f"expected a mapping of keys, got {_show(data)}")
    known = {f.name: f for f in fields(cls) if f.metadata.get("kind") != "internal"}
    for k in data:
        if not isinstance(k, str):
            _expect(src, _join(path, str(k)), "keys must be strings")
        if k not in known:
            near = difflib.get_close_matches(k, known, n=1, cutoff=0.5)
            hint = f" (did you mean '{near[0]}'?)" if near else \
                f" (valid keys: {', '.join(known)})"
            _expect(src, _join(path, k), f"unknown key{hint}")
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
            "output": Output}[name]


def _join(path, name):
    return f"{path}.{name}" if path else name


def parse_scene(data: Any, source: str = "<scene>") -> Scene:
    """Validate a mapping (as read from YAML) into a :class:`Scene`."""
    if not isinstance(data, dict):
        raise SceneError(source, "", f"expected a mapping at the top level, got {_show(data)}")
    dim = data.get("dimension")
    if "dimension" not in data:  # a misspelt 'dimension' is an unknown key, not a missing one
        near = difflib.get_close_matches("dimension", [k for k in data if isinstance(k, str)],
                                         n=1, cutoff=0.75)
        if near:
            raise SceneError(source, near[0], "unknown key (did you mean 'dimension'?)")
    if dim not in (2, 3) or isinstance(dim, bool):
        if "dimension" not in data:
            raise SceneError(source, "dimension", "missing key: 2 or 3")
        raise SceneError(source, "dimension", f"expected 2 or 3, got {dim!r}")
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


def _check_consistency(s: Scene):
    src, d = s.source, s.discretisation
    _check_box(src, "container", s.container)
    if not s.fluid_blocks:
        raise SceneError(src, "fluid_blocks", "expected at least one fluid block")
    tol = 1e-9 * max(abs(v) for v in s.container.upper + s.container.lower) + 1e-12
    for i, b in enumerate(s.fluid_blocks):
        _check_box(src, f"fluid_blocks[{i}]", b)
        if not s.container.contains(b, tol):
            raise SceneError(src, f"fluid_blocks[{i}]",
                             f"box {b.lower}..{b.upper} lies outside the container "
                             f"{s.container.lower}..{s.container.upper}")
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
                         f"asks for about {estimate:,} particles (limit {MAX_PARTICLES:,})")
    if s.time.dt_min >= s.time.dt_max:
        raise SceneError(src, "time.dt_min", "must be smaller than time.dt_max")
    if len(s.output.resolution) != 2 or min(s.output.resolution) < 16:
        raise SceneError(src, "output.resolution", "expected (width, height), each >= 16 px")


def estimate_particles(s: Scene) -> int:
    """Upper estimate of fluid + wall + dummy particles, before anything is allocated."""
    dx = s.discretisation.dx
    fluid = sum(math.prod(int((hi - lo) / dx) + 1 for lo, hi in zip(b.lower, b.upper))
                for b in s.fluid_blocks)
    layers = 1 + (s.discretisation.dummy_layers or math.ceil(s.discretisation.support_ratio))
    shell = math.prod(int((hi - lo) / dx) + 1 + 2 * layers
                      for lo, hi in zip(s.container.lower, s.container.upper)) - \
        math.prod(int((hi - lo) / dx) + 1 for lo, hi in zip(s.container.lower, s.container.upper))
    obst = sum(math.prod(int((hi - lo) / dx) + 1 for lo, hi in zip(b.lower, b.upper))
               for b in s.obstacles)
    return fluid + max(shell, 0) + obst


class _Loader(yaml.SafeLoader):
    """Safe loading (tags never construct objects) that also reads ``1e-3`` as a float.

    PyYAML follows YAML 1.1, where a float needs a dot (``1.0e-3``); ``1e-3`` would be a string.
    """


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"), list("-+0123456789"))


def _yaml(text):
    return yaml.load(text, Loader=_Loader)


def load_scene(path: str | Path, overrides: list[str] | None = None) -> Scene:
    """Read and validate a YAML scene file; ``overrides`` are ``key.path=value`` strings."""
    path = Path(path)
    src = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise SceneError(src, "", f"cannot read scene file: {e.strerror}") from None
    except UnicodeDecodeError as e:
        raise SceneError(src, "", f"cannot read scene file: not UTF-8 text "
                                  f"(byte {e.start})") from None
    try:
        data = _yaml(text)  # safe: tags never construct objects
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise SceneError(src, "", f"not valid YAML{where}: {getattr(e, 'problem', e)}") from None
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
    except yaml.YAMLError:
        raise SceneError(source, path, f"override value {raw!r} is not valid YAML") from None
    if not isinstance(data, dict):
        raise SceneError(source, "", "expected a mapping at the top level")
    node, parts = data, path.split(".")
    for i, p in enumerate(parts[:-1]):
        nxt = node.get(p)
        if nxt is None:
            nxt = node[p] = {}
        if not isinstance(nxt, dict):
            raise SceneError(source, ".".join(parts[:i + 1]), "is not a section")
        node = nxt
    node[parts[-1]] = value
    return data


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
            default = "(see text)" if f.default is None else repr(f.default)
        elif f.default_factory is not MISSING:
            default = repr(f.default_factory())
            if is_dataclass(f.default_factory()):
                default = "(defaults)"
        else:
            default = "**required**"
        kind = meta["kind"]
        if meta.get("choices"):
            kind += ": " + " \\| ".join(str(c) for c in meta["choices"])
        if kind == "list" and is_dataclass(meta["item"]):
            kind = "list of boxes"
        rows.append((name, kind, meta.get("unit", ""), default, meta["doc"]))
        if kind == "list of boxes":
            _doc_rows(meta["item"], name + "[]", rows)


def scene_docs() -> str:
    rows: list = []
    _doc_rows(Scene, "", rows)
    out = ["| key | type | unit | default | meaning |", "|---|---|---|---|---|"]
    out += [f"| `{k}` | {t} | {u} | {d} | {m.replace('|', chr(92) + '|')} |"
            for k, t, u, d, m in rows]
    return "\n".join(out) + "\n"

"""Scene parsing: a mapping read from YAML -> a validated :class:`~.schema.Scene`.

Bad input never starts a run: it raises :class:`~.schema.SceneError` naming the file, the key
path and what was expected.
"""
from __future__ import annotations

import difflib
import math
import re
import reprlib
from dataclasses import MISSING, fields, is_dataclass
from typing import Any

from ..constants import INT_LIMIT, MAX_OBSTACLES, MAX_PARTICLES
from .budget import check_memory, count_text, estimate_particles
from .schema import REMOVED_KEYS, Box, Scene, SceneError, join as _join, section_class as _cls

# Smallest support ratio that still leaves a quadratic fit enough lattice neighbours with a
# margin (6 or 10 basis terms need well over 6 or 10 points: the (+-1, +-1) diagonal ring at
# ratio sqrt(2) is the first that makes the 2D moment matrix non-singular).
MIN_SUPPORT_RATIO = {2: 2.0, 3: 1.8}
MAX_RESOLUTION = 16384       # px per side of a frame
MIN_RESOLUTION = (160, 120)  # smaller frames have no room for the axis labels (render/)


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
            _expect(src, path, f"{short(v)} is out of range (at most {INT_LIMIT:,} in size)")
    else:
        try:
            v = float(v)
        except OverflowError:  # an int beyond the float range, e.g. 10**400
            _expect(src, path, f"expected a finite number{_unit(meta)}, got {short(v)}")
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


def short(v) -> str:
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
    return f"{type(v).__name__} {short(v)}"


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
                _expect(src, path, f"lists {short(v)} with repeats")
            return v
        else:
            v = [_number(x, src, f"{path}[{i}]", item, meta) for i, x in enumerate(v)]
    elif kind == "section":
        raise AssertionError("sections are parsed by _section")
    if meta.get("choices") is not None and v not in meta["choices"]:
        choices = ", ".join(str(c) for c in meta["choices"])
        _expect(src, path, f"expected one of {choices}, got {short(v)}")
    return v


def _section(cls, data, src, path, dim):
    if not isinstance(data, dict):
        _expect(src, path or "(top level)", f"expected a mapping of keys, got {_show(data)}")
    known = {f.name: f for f in fields(cls) if f.metadata.get("kind") != "internal"}
    for k in data:
        if not isinstance(k, str):
            _expect(src, _join(path, short(k)), f"keys must be strings, got {_show(k)}")
        if k not in known and _join(path, k) in REMOVED_KEYS:
            _expect(src, _join(path, k), f"no longer a key: {REMOVED_KEYS[_join(path, k)]}")
        if k not in known:
            near = difflib.get_close_matches(k, known, n=1, cutoff=0.5) if len(k) < 100 else []
            hint = f" (did you mean '{near[0]}'?)" if near else \
                f" (valid keys: {', '.join(known)})"
            shown = k if len(k) <= 60 and k.isprintable() else short(k)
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
        raise SceneError(source, "dimension", f"expected 2 or 3, got {short(dim)}")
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
        raise SceneError(src, "name", f"{short(name)} cannot name a run folder: expected a "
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
        from .motions import build_motion
        try:
            build_motion(m, s)
        except (ValueError, OSError) as e:
            raise SceneError(src, f"motions[{i}]", str(e)) from None
    if s.motions:
        from .motions import scene_motions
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
                         f"asks for about {count_text(estimate)} particles (limit {MAX_PARTICLES:,})")
    check_memory(s, estimate)
    if s.time.dt_min >= s.time.dt_max:
        raise SceneError(src, "time.dt_min", "must be smaller than time.dt_max")
    res = s.output.resolution
    if len(res) != 2 or not (MIN_RESOLUTION[0] <= res[0] <= MAX_RESOLUTION and
                             MIN_RESOLUTION[1] <= res[1] <= MAX_RESOLUTION):
        raise SceneError(src, "output.resolution",
                         f"expected (width, height) from {MIN_RESOLUTION[0]} x "
                         f"{MIN_RESOLUTION[1]} to {MAX_RESOLUTION} x {MAX_RESOLUTION} px, "
                         f"got {short(res)}")

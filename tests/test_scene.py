"""Scene files: every bad input is refused with a message naming file, key path and expectation."""
from __future__ import annotations

import copy
import re
from pathlib import Path

import pytest
import yaml

from taichi_fpm.scene.parse import MIN_SUPPORT_RATIO
from taichi_fpm.constants import MAX_PARTICLES
from taichi_fpm.scene import SceneError, estimate_particles, load_scene, parse_scene, scene_docs

ROOT = Path(__file__).resolve().parents[1]
MARKER = "<!-- generated: scene keys -->"

BASE = {
    "name": "t",
    "dimension": 2,
    "container": {"lower": [0.0, 0.0], "upper": [0.4, 0.3], "open_top": True},
    "fluid_blocks": [{"lower": [0.0, 0.0], "upper": [0.4, 0.2]}],
    "discretisation": {"dx": 0.01, "support_ratio": 3.0},
}

BASE_3D = {
    "name": "t3",
    "dimension": 3,
    "container": {"lower": [0.0, 0.0, 0.0], "upper": [0.4, 0.2, 0.3]},
    "fluid_blocks": [{"lower": [0.0, 0.0, 0.0], "upper": [0.1, 0.2, 0.2]}],
    "discretisation": {"dx": 0.02},
}


def base(**changes):
    d = copy.deepcopy(BASE)
    d.update(changes)
    return d


def write(tmp_path, data, name="scene.yaml") -> Path:
    p = tmp_path / name
    p.write_text(data if isinstance(data, str) else yaml.safe_dump(data, sort_keys=False))
    return p


def refuse(tmp_path, data, path, *expect):
    """Load ``data`` from a file; assert SceneError naming file, key path and expectations."""
    f = write(tmp_path, data)
    with pytest.raises(SceneError) as ei:
        load_scene(f)
    msg = str(ei.value)
    assert str(f) in msg, msg
    if path:
        assert f": {path}: " in msg, msg
        assert ei.value.path == path
    for e in expect:
        assert e in msg, msg
    return msg


def set_in(d, dotted, value):
    node = d
    parts = dotted.split(".")
    for p in parts[:-1]:
        node = node[int(p)] if isinstance(node, list) else node.setdefault(p, {})
    node[parts[-1]] = value
    return d


# ----------------------------------------------------------------------------- good input
def test_base_scene_loads_with_defaults(tmp_path):
    s = load_scene(write(tmp_path, BASE))
    assert s.source == str(tmp_path / "scene.yaml")
    assert s.dimension == 2 and s.discretisation.dx == 0.01
    assert s.gravity == (0.0, -9.81)
    assert s.material.density == 1000.0 and s.material.viscosity == 1.0e-3
    assert s.h0 == pytest.approx(0.03)
    s3 = parse_scene(copy.deepcopy(BASE_3D), "x.yaml")
    assert s3.gravity == (0.0, 0.0, -9.81)


@pytest.mark.parametrize("f", sorted((ROOT / "scenes").glob("*.yaml")), ids=lambda p: p.name)
def test_shipped_scene_loads(f):
    s = load_scene(f)
    assert s.source == str(f)
    assert s.dimension in (2, 3) and s.fluid_blocks
    assert estimate_particles(s) <= MAX_PARTICLES


def test_some_scenes_are_shipped():
    assert len(list((ROOT / "scenes").glob("*.yaml"))) >= 2


def test_exponent_without_dot_is_a_number(tmp_path):
    # PyYAML (YAML 1.1) alone reads 1e-3 as a string; the scene loader reads it as a float.
    d = base()
    text = yaml.safe_dump(d) + "material: {viscosity: 1e-3, density: 1e3}\n"
    s = load_scene(write(tmp_path, text))
    assert s.material.viscosity == 1e-3 and s.material.density == 1000.0


# ----------------------------------------------------------------------------- bad keys
def test_unknown_key_suggests_nearest(tmp_path):
    d = base()
    d["discretisation"]["supprt_ratio"] = 3.0
    refuse(tmp_path, d, "discretisation.supprt_ratio", "unknown key",
           "did you mean 'support_ratio'")


@pytest.mark.parametrize("section,key,said", [
    ("discretisation", "collision", "discretisation.merge"),
    ("free_surface", "strong_asymmetry", "no scene used it"),
    ("solver", "volume_correction", "removed"),
    ("shifting", "sparse", "never shifted"),
    ("solver", "check_every", "first iteration under solver.tolerance"),
])
def test_a_removed_key_says_what_happened_to_it(tmp_path, section, key, said):
    d = base()
    d.setdefault(section, {})[key] = 0.5 if key != "sparse" else "skip"
    refuse(tmp_path, d, f"{section}.{key}", "no longer a key", said)


def test_unknown_top_level_key_suggests_nearest(tmp_path):
    d = base(fluid_block=[{"lower": [0, 0], "upper": [1, 1]}])
    refuse(tmp_path, d, "fluid_block", "unknown key", "did you mean 'fluid_blocks'")


def test_misspelt_dimension_is_unknown_not_missing(tmp_path):
    d = base()
    d["dimenson"] = d.pop("dimension")
    refuse(tmp_path, d, "dimenson", "unknown key", "did you mean 'dimension'")


def test_unknown_key_without_near_match_lists_valid_keys(tmp_path):
    d = base()
    d["material"] = {"zzzzzz": 1.0}
    refuse(tmp_path, d, "material.zzzzzz", "unknown key", "valid keys: density, viscosity")


def test_unknown_key_in_list_item(tmp_path):
    d = base()
    d["fluid_blocks"][0]["uper"] = [1.0, 1.0]
    refuse(tmp_path, d, "fluid_blocks[0].uper", "unknown key", "did you mean 'upper'")


@pytest.mark.parametrize("dotted,expect", [
    ("discretisation.dx", "missing key: initial particle spacing"),
    ("name", "missing key: run name"),
    ("container.upper", "missing key: upper corner"),
    ("fluid_blocks.0.lower", "missing key: lower corner"),
])
def test_missing_key(tmp_path, dotted, expect):
    d = base()
    node = d
    parts = dotted.split(".")
    for p in parts[:-1]:
        node = node[int(p)] if isinstance(node, list) else node[p]
    del node[parts[-1]]
    path = dotted.replace(".0.", "[0].")
    refuse(tmp_path, d, path, expect)


def test_missing_dimension(tmp_path):
    d = base()
    del d["dimension"]
    refuse(tmp_path, d, "dimension", "missing key", "2 or 3")


def test_missing_section(tmp_path):
    d = base()
    del d["discretisation"]
    refuse(tmp_path, d, "discretisation", "missing key")


# ----------------------------------------------------------------------------- wrong types
@pytest.mark.parametrize("dotted,value,expect", [
    ("discretisation.dx", "0.01", "expected a number in m, got str '0.01'"),
    ("material.density", "heavy", "expected a number in kg/m^3, got str 'heavy'"),
    ("discretisation.dx", True, "expected a number in m, got bool True"),
    ("solver.max_iterations", 10.5, "expected an integer, got 10.5"),
    ("container.open_top", 1, "expected true or false, got int 1"),
    ("output.video", "yes please", "expected true or false, got str"),
    ("fluid_blocks", {"lower": [0, 0], "upper": [0.4, 0.2]}, "expected a list, got dict"),
    ("output.stills", {"a": 1.0}, "expected a list, got dict"),
    ("container.lower", 0.0, "expected a list of 2 numbers in m, got float 0.0"),
    ("container.lower", {"x": 0, "y": 0}, "expected a list of 2 numbers in m, got dict"),
    ("container", [0, 1], "expected a mapping of keys, got list"),
    ("material", 5, "expected a mapping of keys, got int 5"),
    ("name", 12, "expected a string, got int 12"),
    ("discretisation.weight", "cubic", "expected one of gaussian, spline4, bump, got 'cubic'"),
    ("precision", "f16", "expected one of f32, f64, got 'f16'"),
])
def test_wrong_type(tmp_path, dotted, value, expect):
    d = set_in(base(), dotted, value)
    refuse(tmp_path, d, dotted, expect)


def test_wrong_type_inside_vector(tmp_path):
    d = set_in(base(), "container.upper", [0.4, "high"])
    refuse(tmp_path, d, "container.upper[1]", "expected a number, got str 'high'")


def test_wrong_type_inside_list(tmp_path):
    d = set_in(base(), "output.stills", [0.1, "later"])
    refuse(tmp_path, d, "output.stills[1]", "expected a number in s, got str 'later'")


@pytest.mark.parametrize("value", [0, 1, 4, "2", True, 2.5, None])
def test_bad_dimension(tmp_path, value):
    refuse(tmp_path, base(dimension=value), "dimension", "expected 2 or 3")


def test_top_level_not_a_mapping(tmp_path):
    refuse(tmp_path, "- 1\n- 2\n", "", "expected a mapping at the top level, got list")


def test_empty_file(tmp_path):
    refuse(tmp_path, "# nothing\n", "", "expected a mapping at the top level")


# ----------------------------------------------------------------------------- bad values
@pytest.mark.parametrize("value", [0, 0.0, -0.01])
def test_non_positive_dx(tmp_path, value):
    d = set_in(base(), "discretisation.dx", value)
    refuse(tmp_path, d, "discretisation.dx", "must be positive", repr(float(value)))


@pytest.mark.parametrize("value", [0, -1000.0])
def test_non_positive_density(tmp_path, value):
    d = set_in(base(), "material.density", value)
    refuse(tmp_path, d, "material.density", "must be positive")


def test_negative_viscosity(tmp_path):
    d = set_in(base(), "material.viscosity", -1e-3)
    refuse(tmp_path, d, "material.viscosity", "must not be negative")


@pytest.mark.parametrize("dotted,text", [
    ("discretisation.dx", ".nan"),
    ("material.density", ".inf"),
    ("time.end", "-.inf"),
    ("container.upper", "[0.4, .nan]"),
    ("gravity", "[0.0, .inf]"),
])
def test_nan_and_inf_refused(tmp_path, dotted, text):
    d = base()
    d["gravity"] = [0.0, -9.81]
    raw = yaml.safe_dump(d, sort_keys=False)
    f = write(tmp_path, raw)
    with pytest.raises(SceneError) as ei:
        load_scene(f, [f"{dotted}={text}"])
    msg = str(ei.value)
    assert str(f) in msg and dotted in msg, msg
    assert "finite" in msg, msg


def test_nan_integer_refused(tmp_path):
    d = set_in(base(), "solver.max_iterations", float("nan"))
    refuse(tmp_path, d, "solver.max_iterations", "expected an integer")


def test_beta_out_of_range(tmp_path):
    d = set_in(base(), "free_surface.beta", 1.5)
    refuse(tmp_path, d, "free_surface.beta", "must be <= 1.0")


def test_fluid_block_outside_container(tmp_path):
    d = base()
    d["fluid_blocks"].append({"lower": [0.1, 0.0], "upper": [0.5, 0.2]})
    refuse(tmp_path, d, "fluid_blocks[1]", "lies outside the container")


def test_obstacle_outside_container(tmp_path):
    d = base(obstacles=[{"lower": [0.3, 0.0], "upper": [0.45, 0.1]}])
    refuse(tmp_path, d, "obstacles[0]", "outside the container")


def test_obstacle_inside_container_is_fine(tmp_path):
    d = base(obstacles=[{"lower": [0.2, 0.0], "upper": [0.25, 0.05]}])
    s = load_scene(write(tmp_path, d))
    assert s.obstacles[0].lower == (0.2, 0.0)


@pytest.mark.parametrize("dotted,value", [
    ("container.lower", [0.0, 0.0, 0.0]),
    ("fluid_blocks.0.upper", [0.4]),
    ("gravity", [0.0, 0.0, -9.81]),
])
def test_vector_length_must_match_dimension(tmp_path, dotted, value):
    d = set_in(base(), dotted, value)
    path = dotted.replace(".0.", "[0].")
    refuse(tmp_path, d, path, f"has {len(value)} components but dimension is 2")


def test_2d_vectors_in_a_3d_scene(tmp_path):
    d = copy.deepcopy(BASE_3D)
    d["container"]["lower"] = [0.0, 0.0]
    refuse(tmp_path, d, "container.lower", "has 2 components but dimension is 3")


@pytest.mark.parametrize("dim,ratio", [(2, 1.5), (2, 1.99), (3, 1.5)])
def test_support_ratio_too_small_for_quadratic_fit(tmp_path, dim, ratio):
    d = copy.deepcopy(BASE if dim == 2 else BASE_3D)
    d["discretisation"]["support_ratio"] = ratio
    refuse(tmp_path, d, "discretisation.support_ratio", "too small", "quadratic",
           f"need at least {MIN_SUPPORT_RATIO[dim]}")


@pytest.mark.parametrize("dotted,lower,upper,axis", [
    ("container", [0.0, 0.3], [0.4, 0.3], 1),
    ("container", [0.5, 0.0], [0.4, 0.3], 0),
    ("fluid_blocks[0]", [0.0, 0.2], [0.4, 0.1], 1),
    ("obstacles[0]", [0.2, 0.0], [0.2, 0.1], 0),
])
def test_upper_must_exceed_lower(tmp_path, dotted, lower, upper, axis):
    d = base()
    box = {"lower": lower, "upper": upper}
    if dotted == "container":
        d["container"].update(box)
    elif dotted.startswith("fluid"):
        d["fluid_blocks"][0] = box
    else:
        d["obstacles"] = [box]
    refuse(tmp_path, d, dotted, f"upper[{axis}] = {upper[axis]} must exceed "
                                f"lower[{axis}] = {lower[axis]}")


def test_no_fluid_blocks(tmp_path):
    refuse(tmp_path, base(fluid_blocks=[]), "fluid_blocks", "at least one fluid block")


def test_dx_too_coarse(tmp_path):
    d = set_in(base(), "discretisation.dx", 0.1)
    refuse(tmp_path, d, "discretisation.dx", "too coarse")


def test_dt_min_not_below_dt_max(tmp_path):
    d = base(time={"dt_min": 1e-3, "dt_max": 1e-4})
    refuse(tmp_path, d, "time.dt_min", "smaller than time.dt_max")


def test_absurd_particle_count_refused_with_estimate(tmp_path):
    dx = 2e-5
    d = set_in(base(), "discretisation.dx", dx)
    msg = refuse(tmp_path, d, "discretisation.dx", "particles", f"limit {MAX_PARTICLES:,}")
    # the estimate in the message is the one the code computes for that dx
    ok = parse_scene(base(), "ok.yaml")
    ok.discretisation.dx = dx
    est = estimate_particles(ok)
    assert est > MAX_PARTICLES
    assert f"about {est:,} particles" in msg, msg
    # an estimate is cheap: nothing of that size was allocated to reach the verdict
    n = int(re.search(r"about ([\d,]+)", msg).group(1).replace(",", ""))
    assert n == est and n > 0.9 * (0.4 / dx) * (0.2 / dx)


# ----------------------------------------------------------------------------- file level
def test_invalid_yaml_reports_line(tmp_path):
    text = "name: t\ndimension: 2\ncontainer: lower: [0, 0]\n"
    msg = refuse(tmp_path, text, "", "not valid YAML", "at line 3")
    assert "column" in msg


def test_invalid_yaml_unclosed_flow(tmp_path):
    text = "name: t\ndimension: 2\ncontainer: {lower: [0, 0], upper: [1, 1]\n" \
           "fluid_blocks: []\n"
    refuse(tmp_path, text, "", "not valid YAML", "at line")


def test_python_tags_refused_without_constructing(tmp_path, monkeypatch):
    import os
    calls = []
    monkeypatch.setattr(os, "system", lambda *a: calls.append(a) or 0)
    flag = tmp_path / "pwned"
    text = (f"name: !!python/object/apply:os.system ['touch {flag}']\n"
            "dimension: 2\n")
    refuse(tmp_path, text, "", "not valid YAML", "at line 1", "python/object/apply")
    assert not flag.exists()
    assert calls == []
    # and a bare python/name tag is refused the same way
    refuse(tmp_path, "dimension: !!python/name:os.getcwd\n", "", "python/name")


def test_unreadable_file_missing(tmp_path):
    f = tmp_path / "nope.yaml"
    with pytest.raises(SceneError) as ei:
        load_scene(f)
    msg = str(ei.value)
    assert str(f) in msg and "cannot read scene file" in msg, msg
    assert "No such file" in msg


def test_unreadable_file_is_directory(tmp_path):
    d = tmp_path / "dir.yaml"
    d.mkdir()
    with pytest.raises(SceneError) as ei:
        load_scene(d)
    assert str(d) in str(ei.value) and "cannot read scene file" in str(ei.value)


def test_unreadable_file_binary(tmp_path):
    f = tmp_path / "bin.yaml"
    f.write_bytes(b"name: \xff\xfe\x00\x81\n")
    with pytest.raises(SceneError) as ei:
        load_scene(f)
    assert str(f) in str(ei.value) and "not UTF-8" in str(ei.value)


def test_parse_scene_names_its_source():
    d = base()
    d["discretisation"]["dx"] = -1.0
    with pytest.raises(SceneError) as ei:
        parse_scene(d, "from-memory")
    assert str(ei.value).startswith("from-memory: discretisation.dx: ")


def test_scene_error_is_a_value_error():
    assert issubclass(SceneError, ValueError)


# ----------------------------------------------------------------------------- overrides
def test_overrides_good(tmp_path):
    f = write(tmp_path, BASE)
    s = load_scene(f, ["discretisation.dx=0.02", "time.end=5", "material.density=998.2",
                       "container.open_top=false", "output.stills=[0.1, 0.2]",
                       "discretisation.weight=bump", "material.viscosity=1e-3"])
    assert s.discretisation.dx == 0.02
    assert s.time.end == 5.0 and isinstance(s.time.end, float)
    assert s.material.density == 998.2
    assert s.container.open_top is False
    assert s.output.stills == [0.1, 0.2]
    assert s.discretisation.weight == "bump"
    assert s.material.viscosity == 1e-3
    # the file itself is untouched and later overrides win
    assert load_scene(f).discretisation.dx == 0.01
    assert load_scene(f, ["time.end=1", "time.end=3"]).time.end == 3.0


def test_override_value_with_equals_sign(tmp_path):
    f = write(tmp_path, BASE)
    assert load_scene(f, ["name=a=b"]).name == "a=b"


@pytest.mark.parametrize("override,path,expect", [
    ("discretisation.dx=abc", "discretisation.dx", "expected a number"),
    ("discretisation.dx=-1", "discretisation.dx", "must be positive"),
    ("discretisation.dxx=0.01", "discretisation.dxx", "did you mean 'dx'"),
    ("name.sub=1", "name", "is not a section"),
    ("discretisation.dx=[1,", "discretisation.dx", "not valid YAML"),
    ("container.open_top=1", "container.open_top", "expected true or false"),
    ("discretisation.dx", "discretisation.dx", "key.path=value"),
])
def test_overrides_bad(tmp_path, override, path, expect):
    f = write(tmp_path, BASE)
    with pytest.raises(SceneError) as ei:
        load_scene(f, [override])
    msg = str(ei.value)
    assert str(f) in msg and path in msg and expect in msg, msg


def test_override_python_tag_refused(tmp_path):
    f = write(tmp_path, BASE)
    with pytest.raises(SceneError) as ei:
        load_scene(f, ["name=!!python/object/apply:os.getcwd []"])
    assert "not valid YAML" in str(ei.value)


# ----------------------------------------------------------------------------- docs
def test_scene_docs_cover_every_key():
    doc = scene_docs()
    for k in ("name", "dimension", "container.open_top", "fluid_blocks[].lower",
              "discretisation.dx", "material.density", "free_surface.beta", "time.end",
              "solver.tolerance", "output.stills", "obstacles[].upper", "precision"):
        assert f"| `{k}` |" in doc, k
    assert "| `source` |" not in doc  # internal field
    rows = [ln for ln in doc.splitlines() if ln.startswith("| `")]
    assert len(rows) > 30
    for ln in rows:  # five cells each: pipes inside a cell are escaped
        assert len(re.split(r"(?<!\\)\|", ln)) == 7, ln


def test_docs_scenes_md_in_sync_with_scene_docs():
    text = (ROOT / "docs" / "scenes.md").read_text(encoding="utf-8")
    assert MARKER in text, "docs/scenes.md lost its generated-section marker"
    generated = text.split(MARKER + "\n", 1)[1]
    assert generated == scene_docs(), (
        "docs/scenes.md is stale: regenerate the part after the marker with "
        "taichi_fpm.scene.scene_docs()")

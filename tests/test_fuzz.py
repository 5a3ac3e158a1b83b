"""Hostile scene files: fuzz-style tests with a fixed seed.

Many mutated versions of ``scenes/dam_break_2d.yaml`` (wrong types, huge and non-finite numbers,
negative and zero sizes, deleted and unknown keys, deep junk, YAML tags, alias and merge bombs,
binary junk, empty and huge files) must each either load as a valid Scene (when the mutation
happens to be valid) or raise SceneError naming the file and a key path or what is wrong --
never another exception.  Tags never construct objects, and a scene that needs more memory than
the machine has is refused before anything is allocated, with the estimate shown.
"""
from __future__ import annotations

import copy
import dataclasses
import datetime
import math
import random
import re
import time
import tracemalloc
from pathlib import Path

import pytest
import yaml

from taichi_fpm import scene as scene_mod
from taichi_fpm.scene import budget, loading
from taichi_fpm.scene.parse import _show
from taichi_fpm.constants import MAX_PARTICLES
from taichi_fpm.scene import (Scene, SceneError, bytes_per_cell, bytes_per_particle,
                              estimate_memory, estimate_particles, load_scene, parse_scene)

ROOT = Path(__file__).resolve().parents[1]
BASE_FILE = ROOT / "scenes" / "dam_break_2d.yaml"
BASE_TEXT = BASE_FILE.read_text(encoding="utf-8")
BASE = yaml.safe_load(BASE_TEXT)
SEED = 20240611
MAX_MESSAGE = 600  # a message shows a bounded excerpt of the input, never all of it


# ----------------------------------------------------------------------------- helpers
def deep_list(n, leaf=1):
    v = leaf
    for _ in range(n):
        v = [v]
    return v


def deep_dict(n, leaf=1):
    v = leaf
    for _ in range(n):
        v = {"k": v}
    return v


def laughs_py(levels=9, width=9):
    """A Python "billion laughs": width**levels leaves, shared, in a few hundred bytes."""
    v = ["lol"] * width
    for _ in range(levels):
        v = [v] * width
    return v


def recursive_list():
    a = [1.0]
    a.append(a)
    return a


def recursive_dict():
    d = {"lower": [0.0, 0.0]}
    d["upper"] = d
    return d


HOSTILE = [
    "x", "", " ", "0.01", "nan", ".inf", "-.inf", "yes", "~", "\x00", "é" * 10, "x" * 100_000,
    [], [1, 2, 3], [[0.1, 0.2]], ["a", "b"], [None], {}, {"a": 1}, {"lower": [0, 0]},
    None, True, False,
    10**400, -10**400, 10**5000, 2**31, -2**31, 2**63, 2**31 - 1,
    math.nan, math.inf, -math.inf, 0, 0.0, -0.0, -1, -0.01, -1e308, 1e308, 5e-324, 1e-300,
    2, 3, 2.0, 0.5, 1.5, 1e6,
    b"\xff\xfe", (1, 2), {1, 2}, 1 + 2j, datetime.date(2001, 12, 14), object(),
    deep_list(200), deep_dict(200), deep_list(50_000), laughs_py(), recursive_list(),
    recursive_dict(), {1: 2}, {None: 1}, {(1, 2): 3},
]

TAGS = [
    "!!python/object/apply:os.system ['echo hi']",
    "!!python/object/apply:builtins.open ['{marker}', 'w']",
    "!!python/object/new:builtins.open ['{marker}', 'w']",
    "!!python/object:builtins.object {{}}",
    "!!python/name:os.system",
    "!!python/module:os",
    "!!python/tuple [1, 2]",
    "!!python/complex 1+2j",
    "!custom 1",
    "!<tag:example.com,2000:x> 1",
    "!!float abc",
    "!!int 12x",
    "!!bool maybe",
    "!!binary aGVsbG8=",
    "!!timestamp 2001-12-14",
    "!!set {{a, b}}",
    "!!omap [a: 1, b: 2]",
    "!!str 0.01",
    "!!null ''",
    "!!float 0.01",
]


def paths(node, prefix=()):
    """Every node below ``node`` (mapping values and list items), as key/index paths
    (not inside junk that an earlier mutation put there)."""
    out = []
    if len(prefix) > 6:
        return out
    if isinstance(node, dict):
        for k, v in node.items():
            out.append(prefix + (k,))
            out += paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out.append(prefix + (i,))
            out += paths(v, prefix + (i,))
    return out


def get(d, path):
    for p in path:
        d = d[p]
    return d


def put(d, path, value):
    get(d, path[:-1])[path[-1]] = value


def dotted(path):
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else p)
    return out


def scene_to_data(s: Scene) -> dict:
    """A parsed Scene back to plain YAML-able data (what a file would hold)."""
    def plain(v):
        if isinstance(v, (tuple, list)):
            return [plain(x) for x in v]
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        return v
    d = plain(dataclasses.asdict(s))
    del d["source"]
    return d


def check_outcome(call, src, what):
    """Run ``call``: a valid Scene that round-trips, or a SceneError naming ``src``."""
    try:
        s = call()
    except SceneError as e:
        msg = str(e)
        assert e.source == src and msg.startswith(f"{src}: "), (what, msg)
        assert len(msg) < len(src) + MAX_MESSAGE, (what, msg[:300])
        if e.path:
            assert f"{src}: {e.path}: " in msg, (what, msg)
            assert len(e.path) < 200, (what, e.path[:300])
        rest = msg[len(src) + 2:]
        assert len(rest.split(": ", 1)[-1].strip()) > 5, (what, msg)  # says what is wrong
        return e
    except Exception as e:  # pragma: no cover - the point of the test
        pytest.fail(f"{what}: {type(e).__name__} escaped: {str(e)[:300]}")
    assert isinstance(s, Scene), what
    again = parse_scene(scene_to_data(s), s.source)  # the checks accept their own output
    assert again == s, what
    return s


def mutate(rng: random.Random, data: dict, n: int) -> tuple[dict, list]:
    d = copy.deepcopy(data)
    log = []
    for _ in range(n):
        ps = paths(d)
        op = rng.choice(("replace", "replace", "replace", "delete", "insert", "junk"))
        if op == "replace" and ps:
            p = rng.choice(ps)
            v = rng.choice(HOSTILE)
            put(d, p, v)
            log.append(f"{dotted(p)} = {type(v).__name__}")
        elif op == "delete" and ps:
            p = rng.choice(ps)
            parent = get(d, p[:-1])
            del parent[p[-1]]
            log.append(f"del {dotted(p)}")
        elif op == "insert":
            maps = [()] + [p for p in ps if isinstance(get(d, p), dict)]
            p = rng.choice(maps)
            k = rng.choice(("zzz", "dxx", "Dimension", "lower ", "", "__class__", "x" * 500,
                            "fluid_block", "density\n"))
            get(d, p)[k] = rng.choice(HOSTILE[:30])
            log.append(f"insert {dotted(p + (k[:20],))}")
        else:
            p = rng.choice(ps) if ps else ("name",)
            put(d, p, rng.choice((deep_list, deep_dict))(rng.choice((200, 1000, 20_000))))
            log.append(f"junk at {dotted(p)}")
    return d, log


# ----------------------------------------------------------------------------- the base
def test_base_scene_is_valid():
    s = check_outcome(lambda: load_scene(BASE_FILE), str(BASE_FILE), "base")
    assert isinstance(s, Scene) and s.name == "dam_break_2d"


# ----------------------------------------------------------------------------- dict fuzz
def test_fuzz_mutated_dicts():
    rng = random.Random(SEED)
    refused = valid = 0
    for case in range(1200):
        d, log = mutate(rng, BASE, rng.choice((1, 1, 1, 2, 3)))
        src = f"fuzz-{case}"
        out = check_outcome(lambda: parse_scene(d, src), src, f"case {case}: {log}")
        if isinstance(out, SceneError):
            refused += 1
        else:
            valid += 1
    assert refused > 800 and valid > 10, (refused, valid)  # both outcomes exercised


def test_fuzz_every_leaf_with_every_hostile_value():
    """Exhaustive over leaves x hostile values (the random test samples; this covers)."""
    n = 0
    for p in paths(BASE):
        for v in HOSTILE:
            d = copy.deepcopy(BASE)
            put(d, p, v)
            check_outcome(lambda: parse_scene(d, "leaf"), "leaf",
                          f"{dotted(p)} = {_show(v)}")
            n += 1
    assert n > 1000


@pytest.mark.parametrize("value", [10**400, -10**400, 10**5000, 2**31, 2**63, -2**31 - 1],
                         ids=["1e400", "-1e400", "1e5000", "2^31", "2^63", "-2^31-1"])
@pytest.mark.parametrize("dotted_key", ["discretisation.dx", "solver.max_iterations",
                                        "discretisation.max_neighbours", "output.resolution.0",
                                        "gravity.1", "dimension"])
def test_huge_integers_refused_with_a_short_message(value, dotted_key):
    d = copy.deepcopy(BASE)
    d["gravity"] = [0.0, -9.81]
    d.setdefault("solver", {})
    d.setdefault("free_surface", {})
    parts = [int(p) if p.isdigit() else p for p in dotted_key.split(".")]
    if parts[0] == "output" and "resolution" not in d["output"]:
        d["output"]["resolution"] = [1280, 720]
    put(d, tuple(parts), value)
    e = check_outcome(lambda: parse_scene(d, "big"), "big", dotted_key)
    if dotted_key == "gravity.1" and abs(value) < 2**64:
        return  # a float key: 2**31 m/s^2 is a (silly) finite number
    assert isinstance(e, SceneError), dotted_key
    assert e.path == dotted(tuple(parts)), str(e)


@pytest.mark.parametrize("key,value,path,expect", [
    # found by fuzzing: each of these escaped as another exception type or got through
    ("discretisation.dx", 10**400, "discretisation.dx", "expected a finite number"),
    ("solver.max_iterations", 2**40, "solver.max_iterations", "out of range"),
    ("output.resolution", [10**9, 720], "output.resolution", "to 16384 x 16384 px"),
    ("output.resolution", [64, 48], "output.resolution", "from 160 x 120"),
    ("name", "../../outside", "name", "cannot name a run folder"),
    ("name", "/etc/cron.d/x", "name", "without slashes"),
    ("name", "", "name", "non-empty"),
    ("name", "..", "name", "not '.' or '..'"),
    ("name", "a\x00b", "name", "control characters"),
    ("discretisation.support_ratio", 1e300, "discretisation.dx", "particles"),
    ("discretisation.dx", 1e-300, "discretisation.dx", "particles (limit"),
    ("dimension", 10**5000, "dimension", "an integer of more than 4000 digits"),
], ids=lambda v: v if isinstance(v, str) and len(v) < 30 else type(v).__name__)
def test_regressions(key, value, path, expect):
    d = copy.deepcopy(BASE)
    d.setdefault("solver", {})
    put(d, tuple(int(p) if p.isdigit() else p for p in key.split(".")), value)
    e = check_outcome(lambda: parse_scene(d, "r"), "r", key)
    assert isinstance(e, SceneError) and e.path == path and expect in str(e), str(e)


def test_container_spanning_past_the_float_range():
    d = copy.deepcopy(BASE)
    d["container"]["lower"] = [-1e308, 0.0]
    d["container"]["upper"] = [1e308, 0.584]
    e = check_outcome(lambda: parse_scene(d, "span"), "span", "span")
    assert isinstance(e, SceneError) and e.path == "container" and "inf m" in str(e)
    # a span/dx beyond the float range is counted exactly (it raised OverflowError)
    d["container"] = {"lower": [0.0, 0.0], "upper": [1e10, 1e10]}
    d["fluid_blocks"] = [{"lower": [0.0, 0.0], "upper": [1e10, 1e10]}]
    d["discretisation"]["dx"] = 1e-300
    e = check_outcome(lambda: parse_scene(d, "span"), "span", "span")
    assert isinstance(e, SceneError) and e.path == "discretisation.dx", str(e)
    assert re.search(r"asks for about (9\.99e619|1\.00e620) particles", str(e)), str(e)
    # a subnormal dx (Taichi's CPU backend flushes these to zero) is refused either way
    d["discretisation"]["dx"] = 5e-324
    e = check_outcome(lambda: parse_scene(d, "span"), "span", "span")
    assert isinstance(e, SceneError) and e.path == "discretisation.dx", str(e)


def test_too_many_obstacles_refused_by_the_scene_not_the_run():
    d = copy.deepcopy(BASE)
    d["obstacles"] = [{"lower": [0.3 + 0.02 * i, 0.0], "upper": [0.31 + 0.02 * i, 0.01]}
                      for i in range(9)]
    e = check_outcome(lambda: parse_scene(d, "obs"), "obs", "obstacles")
    assert isinstance(e, SceneError) and e.path == "obstacles" and "at most 8" in str(e)
    d["obstacles"] = d["obstacles"][:8]
    assert isinstance(parse_scene(d, "obs"), Scene)


def test_alias_bomb_in_a_dict_is_shown_briefly():
    for where in (("name",), ("output", "stills"), ("fluid_blocks",), ("zzz",),
                  ("container", "lower"), ("discretisation",)):
        d = copy.deepcopy(BASE)
        put(d, where, laughs_py())
        t = time.perf_counter()
        e = check_outcome(lambda: parse_scene(d, "bomb"), "bomb", where)
        assert isinstance(e, SceneError)
        assert time.perf_counter() - t < 0.5, where


# ----------------------------------------------------------------------------- text fuzz
def dump(d) -> str:
    return yaml.safe_dump(d, sort_keys=False, allow_unicode=False)


def yaml_able(v):
    try:
        yaml.safe_dump(v)
        return True
    except (yaml.YAMLError, RecursionError, ValueError):
        return False


def test_fuzz_mutated_files(tmp_path):
    rng = random.Random(SEED + 1)
    f = tmp_path / "scene.yaml"
    n = 0
    while n < 200:
        d, log = mutate(rng, BASE, rng.choice((1, 2)))
        if not yaml_able(d) or "junk" in " ".join(log) and rng.random() < 0.7:
            continue
        if len(dump(d)) > 20_000:  # PyYAML reads ~100 KB/s; big files are tested below
            continue
        f.write_text(dump(d), encoding="utf-8")
        check_outcome(lambda: load_scene(f), str(f), log)
        n += 1


def leaf_lines(text):
    """Line numbers of ``key: value`` lines and of ``- item`` lines in the base file."""
    return [i for i, ln in enumerate(text.splitlines())
            if not ln.lstrip().startswith("#") and (": " in ln or ln.lstrip().startswith("- "))]


def replace_value(line: str, new: str) -> str:
    if ": " in line:
        k, _ = line.split(": ", 1)
        return f"{k}: {new}"
    indent = line[:len(line) - len(line.lstrip())]
    return f"{indent}- {new}"


@pytest.mark.parametrize("tag", TAGS)
def test_tags_never_construct(tmp_path, tag):
    marker = tmp_path / "marker"
    lines = BASE_TEXT.splitlines()
    f = tmp_path / "scene.yaml"
    for i in leaf_lines(BASE_TEXT):
        text = "\n".join(lines[:i] + [replace_value(lines[i], tag.format(marker=marker))]
                         + lines[i + 1:]) + "\n"
        f.write_text(text, encoding="utf-8")
        check_outcome(lambda: load_scene(f), str(f), f"{tag} at line {i + 1}")
        assert not marker.exists(), f"{tag} at line {i + 1} constructed an object"
    # in a flow mapping, a list item and an override as well
    f.write_text(BASE_TEXT.replace("open_top: true", "open_top: " + tag.format(marker=marker)))
    check_outcome(lambda: load_scene(f), str(f), tag)
    f.write_text(BASE_TEXT)
    check_outcome(lambda: load_scene(f, ["name=" + tag.format(marker=marker)]), str(f), tag)
    assert not marker.exists()


def test_python_tags_are_refused_with_the_tag_named(tmp_path):
    marker = tmp_path / "marker"
    payload = f"!!python/object/apply:builtins.open ['{marker}', 'w']"
    f = tmp_path / "scene.yaml"
    f.write_text(BASE_TEXT.replace("name: dam_break_2d", "name: " + payload))
    with pytest.raises(SceneError) as ei:
        load_scene(f)
    assert "not valid YAML at line" in str(ei.value) and "python/object/apply" in str(ei.value)
    assert not marker.exists()
    # the control: an unsafe loader would have run it (so the payload above is live)
    yaml.unsafe_load(payload).close()
    assert marker.exists()


def billion_laughs(levels=9, width=9):
    out = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for i in range(1, levels):
        out.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * width) + "]")
    return out


def merge_bomb(levels=9, width=9):
    out = ["m0: &m0 {" + ", ".join(f"k{j}: {j}" for j in range(width)) + "}"]
    for i in range(1, levels):
        out.append(f"m{i}: &m{i} {{<<: [" + ", ".join([f"*m{i - 1}"] * width) + "]}")
    return out


@pytest.mark.parametrize("kind", ["laughs", "merge"])
@pytest.mark.parametrize("use", ["unknown", "name", "stills", "fluid_blocks", "container"])
def test_alias_bombs_are_quick_and_small(tmp_path, kind, use):
    bomb = billion_laughs() if kind == "laughs" else merge_bomb()
    last = bomb[-1].split(":")[0]
    text = BASE_TEXT
    # the bomb is defined under an unknown top-level key and then used somewhere
    text += "junk:\n" + "\n".join("  " + ln for ln in bomb) + "\n"
    if use == "name":
        text = text.replace("name: dam_break_2d", f"name: *{last}")
    elif use == "stills":
        text = text.replace("stills: [0.1, 0.2, 0.4, 0.6, 0.8]", f"stills: *{last}")
    elif use == "fluid_blocks":
        text = text.replace("fluid_blocks:\n  - {lower: [0.0, 0.0], upper: [0.146, 0.292]}\n",
                            f"fluid_blocks: [*{last}]\n")
    elif use == "container":
        text = text.replace("container: {lower: [0.0, 0.0], upper: [0.584, 0.584], open_top: "
                            "true}", f"container: *{last}")
    if use != "unknown":  # the bomb goes first so that its anchors are defined before use
        text = "junk:\n" + "\n".join("  " + ln for ln in bomb) + "\n" + \
            text.split("junk:\n")[0]
    f = tmp_path / "scene.yaml"
    f.write_text(text)
    traced = kind == "laughs" or use == "unknown"  # tracing slows PyYAML down 20x
    if traced:
        tracemalloc.start()
    t = time.perf_counter()
    try:
        e = check_outcome(lambda: load_scene(f), str(f), (kind, use))
    finally:
        peak = tracemalloc.get_traced_memory()[1] if traced else 0
        tracemalloc.stop()
    assert isinstance(e, SceneError), (kind, use)
    assert time.perf_counter() - t < 5.0
    assert peak < 20 * 2**20, f"{kind} at {use}: {peak / 2**20:.0f} MiB"
    if kind == "merge":
        assert "merge keys (<<) copy more than" in str(e)


def test_ordinary_merge_keys_still_work(tmp_path):
    text = BASE_TEXT.replace(
        "fluid_blocks:\n  - {lower: [0.0, 0.0], upper: [0.146, 0.292]}\n",
        "block: &b {lower: [0.0, 0.0], upper: [0.146, 0.292]}\n"
        "fluid_blocks:\n  - {<<: *b}\n")
    f = tmp_path / "scene.yaml"
    f.write_text(text)
    e = check_outcome(lambda: load_scene(f), str(f), "merge")
    assert isinstance(e, SceneError) and e.path == "block"  # the anchor's key is unknown...
    f.write_text(text.replace("block: &b", "fluid_blocks: [&b").replace(
        "0.292]}\nfluid_blocks:\n  - {<<: *b}\n", "0.292]}, {<<: *b, upper: [0.1, 0.1]}]\n"))
    s = check_outcome(lambda: load_scene(f), str(f), "merge")  # ...a merge is fine
    assert isinstance(s, Scene)
    assert s.fluid_blocks[1].lower == (0.0, 0.0) and s.fluid_blocks[1].upper == (0.1, 0.1)


@pytest.mark.parametrize("depth", [40, 200, 1000, 50_000])
@pytest.mark.parametrize("kind", ["list", "dict", "mixed"])
def test_deeply_nested_yaml(tmp_path, depth, kind):
    depth = min(depth, 10_000)  # 50,000 is beyond the file size limit: that refusal is tested below
    if kind == "list":
        junk = "[" * depth + "]" * depth
    elif kind == "dict":
        junk = "{a: " * depth + "1" + "}" * depth
    else:
        junk = "[{a: " * (depth // 2) + "1" + "}]" * (depth // 2)
    f = tmp_path / "scene.yaml"
    f.write_text(BASE_TEXT.replace("name: dam_break_2d", "name: " + junk))
    e = check_outcome(lambda: load_scene(f), str(f), (kind, depth))
    assert isinstance(e, SceneError)
    assert "nested more than" in str(e) or "expected a string" in str(e), str(e)


def test_block_style_nesting(tmp_path):
    junk = "".join("  " * i + "- \n" for i in range(100)) + "  " * 100 + "- 1\n"
    f = tmp_path / "scene.yaml"
    f.write_text("stuff:\n" + junk + BASE_TEXT)
    e = check_outcome(lambda: load_scene(f), str(f), "block")
    assert "nested more than" in str(e), str(e)


@pytest.mark.parametrize("text", [
    "", " ", "\n\n", "# only a comment\n", "---\n", "---\n...\n", "~\n", "null\n", "42\n",
    "'a string'\n", "- 1\n- 2\n", "[]\n", "{}\n", "!!set {a, b}\n", "!!binary aGVsbG8=\n",
    "2001-12-14\n", "true\n", ".nan\n", "a: 1\n---\nb: 2\n", "? [a, b]\n: 1\n",
    "{[1]: 2}\n", "a: b: c\n", "\t name: x\n", "name: 'unclosed\n", "name: x\n  dimension: 2\n",
    "&a [*a]\n", "*undefined\n", "%YAML 9.9\n---\na: 1\n", "%TAG ! tag:x,2000:\n---\n!y 1\n",
    "name: a\x00b\n", "name: \x07\n", "\ufeffname: x\n", "name: \ud7ff\n",
    "dimension: 2\n" * 3, "1: 2\n", "null: 1\n", "? !!python/name:os.system\n: 1\n",
])
def test_junk_files(tmp_path, text):
    f = tmp_path / "scene.yaml"
    f.write_text(text, encoding="utf-8", errors="surrogatepass")
    e = check_outcome(lambda: load_scene(f), str(f), repr(text))
    assert isinstance(e, SceneError)


def test_random_binary_files(tmp_path):
    rng = random.Random(SEED + 2)
    f = tmp_path / "scene.yaml"
    for i in range(200):
        n = rng.choice((1, 10, 100, 1000))
        if i % 3 == 0:  # random bytes
            data = bytes(rng.randrange(256) for _ in range(n))
        elif i % 3 == 1:  # the base file with a few bytes flipped
            b = bytearray(BASE_TEXT.encode())
            for _ in range(rng.choice((1, 3, 10))):
                b[rng.randrange(len(b))] = rng.randrange(256)
            data = bytes(b)
        else:  # printable junk, YAML's special characters weighted up
            data = "".join(rng.choice("{}[]:-?&*!|>'\"%@`#,\n\t abc019.") for _ in
                           range(n)).encode()
        f.write_bytes(data)
        check_outcome(lambda: load_scene(f), str(f), f"binary {i}: {data[:40]!r}")


@pytest.mark.parametrize("encoding", ["utf-16", "utf-32", "latin-1"])
def test_other_encodings(tmp_path, encoding):
    f = tmp_path / "scene.yaml"
    f.write_bytes(BASE_TEXT.replace("dam_break_2d", "dämm").encode(encoding))
    e = check_outcome(lambda: load_scene(f), str(f), encoding)
    assert isinstance(e, SceneError) and "not UTF-8" in str(e)


def test_file_just_over_the_limit_refused(tmp_path):
    f = tmp_path / "scene.yaml"
    f.write_text(BASE_TEXT + "#" * (loading.MAX_SCENE_BYTES - len(BASE_TEXT) + 1))
    e = check_outcome(lambda: load_scene(f), str(f), "limit")
    assert isinstance(e, SceneError) and "larger than 65,536 bytes" in str(e)
    f.write_text(BASE_TEXT + "#" * (loading.MAX_SCENE_BYTES - len(BASE_TEXT)))
    assert isinstance(check_outcome(lambda: load_scene(f), str(f), "limit"), Scene)


def test_huge_file_refused_without_parsing(tmp_path):
    f = tmp_path / "scene.yaml"
    f.write_text(BASE_TEXT + "# " + "x" * (20 * 2**20) + "\n")
    t = time.perf_counter()
    e = check_outcome(lambda: load_scene(f), str(f), "huge")
    assert time.perf_counter() - t < 1.0
    assert isinstance(e, SceneError) and "larger than" in str(e)


def test_largest_allowed_file_is_handled_quickly(tmp_path):
    n = (loading.MAX_SCENE_BYTES - len(BASE_TEXT) - 100) // 5
    f = tmp_path / "scene.yaml"
    f.write_text(BASE_TEXT.replace("stills: [0.1, 0.2, 0.4, 0.6, 0.8]",
                                   "stills: [" + ", ".join(["0.1"] * n) + "]"))
    assert f.stat().st_size <= loading.MAX_SCENE_BYTES
    t = time.perf_counter()
    s = check_outcome(lambda: load_scene(f), str(f), "large")
    assert isinstance(s, Scene) and len(s.output.stills) == n
    assert time.perf_counter() - t < 5.0


def test_endless_file_is_not_read_to_the_end():
    dev = Path("/dev/zero")
    if not dev.exists():
        pytest.skip("no /dev/zero")
    e = check_outcome(lambda: load_scene(dev), str(dev), "/dev/zero")
    assert isinstance(e, SceneError) and "larger than" in str(e)


@pytest.mark.parametrize("override", [
    "=1", ".=1", "a..b=1", "fluid_blocks.0.lower=[1, 2]", "name.x.y=1", "discretisation=5",
    "discretisation.dx=" + "[" * 5000, "discretisation.dx=" + "9" * 5000,
    "discretisation.dx=!!python/object/apply:os.getcwd []", "zzz=" + "x" * 10_000,
    "discretisation.dx=.nan", "discretisation.dx=1e400",
    "output.resolution=[1e300, 1]", "x" * 10_000 + "=1",
], ids=lambda o: o[:40])
def test_hostile_overrides(override):
    e = check_outcome(lambda: load_scene(BASE_FILE, [override]), str(BASE_FILE), override[:40])
    assert isinstance(e, SceneError)


def test_a_null_section_override_means_its_defaults():
    """``time=~`` is not an error: a section set to null takes its defaults, so the file's
    ``time: {end: 2.0}`` gives way to the default end time."""
    from taichi_fpm.scene.schema import Time
    s = check_outcome(lambda: load_scene(BASE_FILE, ["time=~"]), str(BASE_FILE), "time=~")
    assert load_scene(BASE_FILE).time.end == 2.0
    assert s.time == Time() and s.time.end == 1.0


# ----------------------------------------------------------------------------- memory
def test_bytes_per_particle_matches_the_fields():
    """Count what fields.Fields and the cell list really allocate per particle of capacity."""
    import taichi as ti
    from taichi.lang.field import Field
    from taichi.lang.matrix import MatrixField
    from taichi.lang.struct import StructField

    from taichi_fpm.solver import fields as fields_mod
    from taichi_fpm.solver.neighbours import CellList

    size = {ti.f64: 8, ti.f32: 4, ti.i32: 4, ti.i64: 8, ti.u8: 1, ti.i8: 1}

    def nbytes(x):
        if isinstance(x, StructField):
            return sum(nbytes(m) for m in x.field_dict.values())
        if isinstance(x, dict):
            return sum(nbytes(m) for m in x.values())
        if isinstance(x, MatrixField):
            return math.prod(x.shape) * x.n * x.m * size[x.dtype]
        if isinstance(x, Field):
            return math.prod(x.shape) * size[x.dtype]
        return 0

    def total(dim, cap, k):
        f = fields_mod.Fields(dim, cap, k, 10)
        cells = CellList(f)
        f.escaped[None]   # materialise now: pending fields share one tree of <= 1024 SNodes
        # the lanes' sums grow like sqrt(capacity), not per particle (a few hundred bytes)
        return sum(nbytes(v) for n, v in vars(f).items() if n != "lane_sums") + \
            sum(nbytes(v) for v in vars(cells).values())

    for dim, k in ((2, 54), (3, 20)):
        a, b = total(dim, 640, k), total(dim, 1280, k)
        # per particle, plus 4 f64 block partial sums and the hole filling's 2 i32 block
        # counts per 64 particles (estimate_memory)
        assert (b - a) / 640 == bytes_per_particle(dim, k, "f64") + 0.625, (dim, (b - a) / 640)


def test_memory_estimate_of_the_base_scene():
    s = load_scene(BASE_FILE)
    n, k = estimate_particles(s), scene_mod.default_capacity(2, 3.0)
    assert k == 54 and bytes_per_particle(2, k, "f64") == 3808
    assert bytes_per_particle(3, 189, "f64") == 13192
    # per cell: the cell list's 4 i32, the multigrid's levels (twice the grid at most) with a
    # 3^d stencil, right side, two unknowns and an inverse diagonal each
    assert bytes_per_cell(2, "f64") == 16 + 2 * (13 * 8 + 4)
    assert bytes_per_cell(3, "f64") == 16 + 2 * (31 * 8 + 4)
    # the particles' fields are most of it: 9,531 x 3,808 bytes, and 22,192 cells (with the
    # open top's headroom) x 232 bytes = 19 % more
    f64 = estimate_memory(s)
    assert n * 3808 < f64 < n * 3808 * 1.25
    s.precision = "f32"     # floats halve, the integer fields stay: 59 % of the f64 figure
    assert estimate_memory(s) < 0.65 * f64
    s.discretisation.max_neighbours = 200  # an explicit capacity replaces the estimate
    assert estimate_memory(s) > n * bytes_per_particle(2, 200, "f32")


def test_scene_that_fits_in_memory_passes(monkeypatch):
    s = load_scene(BASE_FILE)
    need = estimate_memory(s)
    monkeypatch.setattr(budget, "available_memory", lambda: int(need / 0.8) + 1)
    assert load_scene(BASE_FILE) == s


def test_scene_that_does_not_fit_is_refused_with_the_estimate(monkeypatch, tmp_path):
    s = load_scene(BASE_FILE)
    need, n = estimate_memory(s), estimate_particles(s)
    avail = int(need / 0.8) - 1
    monkeypatch.setattr(budget, "available_memory", lambda: avail)
    with pytest.raises(SceneError) as ei:
        load_scene(BASE_FILE)
    msg = str(ei.value)
    assert ei.value.path == "discretisation.dx"
    assert msg.startswith(f"{BASE_FILE}: discretisation.dx: asks for about {n:,} particles "
                          f"needing about {need / 2**20:,.1f} MiB"), msg
    assert f"this machine has {avail / 2**20:,.1f} MiB available" in msg, msg
    assert "3,808 bytes each" in msg


def test_large_3d_scene_refused_before_allocation(monkeypatch, tmp_path):
    """~20 M particles in 3D is under MAX_PARTICLES but needs ~185 GiB: refused, not built."""
    import taichi_fpm.solver.fields as fields_mod
    monkeypatch.setattr(fields_mod.Fields, "__init__",
                        lambda *a, **k: pytest.fail("fields allocated"))
    monkeypatch.setattr(budget, "available_memory", lambda: 64 * 2**30)
    d = {"name": "big3d", "dimension": 3,
         "container": {"lower": [0, 0, 0], "upper": [1.0, 0.5, 1.0]},
         "fluid_blocks": [{"lower": [0, 0, 0], "upper": [0.5, 0.5, 0.5]}],
         "discretisation": {"dx": 0.002}}
    f = tmp_path / "big.yaml"
    f.write_text(yaml.safe_dump(d))
    with pytest.raises(SceneError) as ei:
        load_scene(f)
    msg = str(ei.value)
    s = parse_scene(dict(d, discretisation={"dx": 0.02}), "x")
    s.discretisation.dx = 0.002
    n, need = estimate_particles(s), estimate_memory(s)
    assert n < MAX_PARTICLES and need > 100 * 2**30
    assert f"{f}: discretisation.dx: asks for about {n:,} particles needing about " \
           f"{need / 2**30:,.1f} GiB" in msg, msg
    assert "this machine has 64.0 GiB available" in msg, msg


def test_unknown_memory_skips_the_check(monkeypatch):
    monkeypatch.setattr(budget, "available_memory", lambda: None)
    d = copy.deepcopy(BASE)
    d["discretisation"]["max_neighbours"] = 2**31 - 1  # would need petabytes
    assert isinstance(parse_scene(d, "x"), Scene)
    monkeypatch.setattr(budget, "available_memory", lambda: 2**40)
    e = check_outcome(lambda: parse_scene(d, "x"), "x", "max_neighbours")
    assert isinstance(e, SceneError) and "PiB" not in str(e) and "GiB" in str(e)


def test_available_memory_is_plausible():
    m = scene_mod.available_memory()
    assert m is None or 2**26 < m < 2**50

"""Scene files: reading YAML safely and bounded, and ``--set`` overrides.

This and :mod:`.parse` are the only code that knows the file format.
"""
from __future__ import annotations

import re
from pathlib import Path

import yaml

from .parse import parse_scene, short as _short
from .schema import Scene, SceneError, join as _join

MAX_SCENE_BYTES = 64 << 10   # a scene is a page of text (shipped: < 1 KiB); PyYAML reads ~100 KiB/s
MAX_DEPTH = 32               # nesting levels in a scene file (a scene needs 4)
MAX_MERGED = 10_000          # key/value pairs that YAML merge keys (<<) may copy in all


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

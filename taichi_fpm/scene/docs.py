"""The scene-key reference (``taichi-fpm scene-docs``, ``docs/scenes.md``) and key defaults,
read off the schema.
"""
from __future__ import annotations

from dataclasses import MISSING, fields, is_dataclass

from .schema import REQUIRED, Box, Scene, join as _join, section_class as _cls


def key_default(path: str):
    """The default of a plain scene key given by its dotted path (``solver.tolerance``);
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

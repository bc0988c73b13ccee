"""A Sphinx extension: the scene reference, generated from the schema when the docs are built.

A page holding a block ``{scene-reference}`` (a fenced directive with no body) gets, in its
place, one section per scene section with a table of every key (type, default, allowed range
or choices, meaning), read from the dataclasses of :mod:`granular.scene` and
:mod:`granular.render.settings` and their ``param`` metadata, and then every shipped scene with
its description and TOML. Nothing generated is committed, so the page cannot drift from the code.
"""

from __future__ import annotations

import re

from granular.scene import OPTIONAL_SECTIONS, SECTIONS, load_scene, shipped_scenes
from granular.schema import field_reference

BLOCK = re.compile(r"^```\{scene-reference\}[^\n]*\n```[ \t]*$", re.M)


def _cell(text: str) -> str:
    """Text for a Markdown table cell."""
    return text.replace("\\", "\\\\").replace("|", "\\|").replace("*", "\\*").replace("\n", " ")


def _code(text: str) -> str:
    return f"`{text}`" if text else ""


def section_markdown(key: str, cls: type, optional: bool) -> list[str]:
    doc = " ".join((cls.__doc__ or "").split())
    lines = [f"## `[{key}]`", "", _cell(doc) if doc else "", ""]
    if optional:
        lines += [f"An optional section: a scene without `[{key}]` has none of it (nothing is "
                  "allocated or compiled for it).", ""]
    lines += ["| key | type | default | allowed | meaning |", "|---|---|---|---|---|"]
    for f in field_reference(cls):
        default = "required" if f.default is None else (_code(f.default) if f.default else "absent")
        allowed = ("one of " + ", ".join(_code(c) for c in f.choices)) if f.choices else _cell(f.allowed)
        lines.append(f"| `{f.name}` | {f.type} | {default} | {allowed} | {_cell(f.doc)} |")
    return lines + [""]


def scenes_markdown() -> list[str]:
    lines = ["## Shipped scenes", "",
             "`granular scenes` lists them with the first line of their descriptions, "
             "`granular scenes NAME` prints one, `granular run NAME` runs it.", ""]
    for name, path in shipped_scenes().items():
        scene = load_scene(str(path))
        lines += [f"### `{name}`", "", scene.description.strip(), "",
                  "```toml", path.read_text().rstrip(), "```", ""]
    return lines


def reference_markdown() -> str:
    """The generated part of the scene reference, as MyST Markdown."""
    lines = []
    for key, cls in SECTIONS.items():
        lines += section_markdown(key, cls, optional=False)
    for key, cls in OPTIONAL_SECTIONS.items():
        lines += section_markdown(key, cls, optional=True)
    lines += scenes_markdown()
    return "\n".join(lines)


def _source_read(app, docname: str, source: list[str]) -> None:
    if BLOCK.search(source[0]):
        source[0] = BLOCK.sub(lambda _: reference_markdown(), source[0])


def setup(app):
    app.connect("source-read", _source_read)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}

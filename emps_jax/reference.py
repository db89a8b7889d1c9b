"""The configuration reference, generated from the dataclasses of
``config``: every section and key with its type, default and the comment
that says what it is and why the default is what it is. The docs' page
"Configuration reference" is this module's ``toml_reference()``."""

from __future__ import annotations

import ast
import dataclasses
import inspect
import io
import textwrap
import tokenize

from . import config

# the tables that sections hold as arrays ([[scene.fluid]], [[output.probes]])
ITEMS = {"scene.fluid, scene.obstacles, scene.bodies": config.Block}
ITEMS_OUTPUT = {"output.probes": config.Probe}


def field_notes(cls) -> dict[str, str]:
    """Each field of the dataclass ``cls`` mapped to its source comments:
    the comment lines just above it and the comment at its end, joined."""
    source = textwrap.dedent(inspect.getsource(cls))
    comments: dict[int, str] = {}
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            comments[tok.start[0]] = tok.string.lstrip("#").strip()
    lines = source.splitlines()
    body = ast.parse(source).body[0].body
    notes, previous_end = {}, body[0].end_lineno if body else 0
    for node in body:
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            above = [
                comments[k]
                for k in range(previous_end + 1, node.lineno)
                if k in comments and lines[k - 1].strip().startswith("#")
            ]
            inline = [
                comments[k]
                for k in range(node.lineno, node.end_lineno + 1)
                if k in comments
            ]
            notes[node.target.id] = " ".join(above + inline)
        previous_end = node.end_lineno
    return notes


def toml_value(value) -> str:
    """``value`` as it is written in a case file."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, tuple):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    return repr(value)


def _table(cls) -> list[str]:
    notes = field_notes(cls)
    rows = ["| key | type | default | meaning |", "|---|---|---|---|"]
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            default = f"`{toml_value(f.default)}`"
        elif f.default_factory is not dataclasses.MISSING:
            default = f"`{toml_value(f.default_factory())}`"
        else:
            default = "required"
        kind = str(f.type).replace("tuple[float, ...]", "list of numbers")
        kind = kind.replace("tuple[Block, ...]", "list of tables")
        kind = kind.replace("tuple[Probe, ...]", "list of tables")
        note = notes.get(f.name, "").replace("|", "\\|")
        rows.append(f"| `{f.name}` | {kind} | {default} | {note} |")
    return rows


def _doc(cls) -> list[str]:
    doc = inspect.getdoc(cls) or ""
    if doc.startswith(f"{cls.__name__}("):  # dataclasses' generated signature
        return []
    return [" ".join(doc.split()), ""]


def toml_reference() -> str:
    """The whole reference as Markdown."""
    out = [
        "# Configuration reference",
        "",
        "A case is a TOML file with the sections below (every key optional,",
        "its default in the table); `emps run CASE --set section.key=value`",
        "overrides one key. An unknown section or key, a value of the wrong",
        "type or an impossible geometry is refused with a message naming the",
        "key and the value. This page is generated from `emps_jax/config.py`",
        "(`emps_jax.reference`), so it lists exactly what the code reads.",
        "",
        "Lengths are in m, times in s, densities in kg/m³; numerics radii,",
        "skin and collision distance are in units of the particle spacing l0.",
        "",
    ]
    for name, cls in config.SECTIONS.items():
        out += [f"## [{name}]", "", *_doc(cls), *_table(cls), ""]
    for title, cls in (*ITEMS.items(), *ITEMS_OUTPUT.items()):
        out += [f"## Items of {title}", "", *_doc(cls), *_table(cls), ""]
    return "\n".join(out)


if __name__ == "__main__":  # python -m emps_jax.reference > docs/configuration.md
    print(toml_reference(), end="")

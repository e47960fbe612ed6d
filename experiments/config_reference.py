"""The reference of every experiment config key (`docs/config.md`), generated from the config dataclasses.

    python -m experiments.config_reference            # rewrite docs/config.md (also `make config-docs`)
    python -m experiments.config_reference --check    # exit 1 when docs/config.md is out of date

Each key gets its type (the field's annotation), its default (the dataclass default, before any preset), the
values the presets set, and its one-line doc: the field's entry in the "Fields:" section of its class
docstring, else the comment on the field's line. A field with neither is listed by `undocumented_keys()`
(a test keeps that list empty).
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import io
import json
import re
import sys
import textwrap
import tokenize
import types
import typing
from pathlib import Path
from typing import Any

from experiments.config import ExperimentConfig, flatten
from experiments.presets import PRESET_NAMES, preset_overrides
from geometry.io import atomic_write_text

REFERENCE_PATH = Path(__file__).resolve().parents[1] / "docs" / "config.md"
_ENTRY = re.compile(r"^    ([A-Za-z_]\w*(?:\s*,\s*[A-Za-z_]\w*)*):\s+(.*)$")


@dataclasses.dataclass
class KeyDoc:
    """One config key of the reference: dotted key, type, default, preset values and its doc."""

    key: str
    type: str
    default: Any
    presets: dict[str, Any]
    doc: str


@dataclasses.dataclass
class SectionDoc:
    """One config section (a dataclass): its key prefix ("" at the top), class, summary and keys."""

    prefix: str
    cls: type
    summary: str
    keys: list[KeyDoc]


def docstring_fields(cls: type) -> dict[str, str]:
    """{field: doc} from the "Fields:" section of a class docstring (continuation lines joined into one
    line; an entry "a, b: text" documents both a and b)."""
    doc = inspect.getdoc(cls) or ""
    out: dict[str, str] = {}
    current: list[str] = []
    inside = False
    for line in doc.splitlines():
        if line.strip() == "Fields:":
            inside = True
            continue
        if not inside:
            continue
        if line.strip() and not line.startswith(" "):  # back at the docstring's margin: the section ended
            break
        match = _ENTRY.match(line)
        if match:
            current = []
            for name in match[1].split(","):
                out[name.strip()] = ""
                current.append(name.strip())
            text = match[2].strip()
        elif line.strip() and current:
            text = line.strip()
        else:
            continue
        for name in current:
            out[name] = f"{out[name]} {text}".strip()
    return out


def comment_fields(cls: type) -> dict[str, str]:
    """{field: doc} from the comments on the lines of a dataclass's own field definitions."""
    source = textwrap.dedent(inspect.getsource(cls))
    comments: dict[int, str] = {}
    for token in tokenize.generate_tokens(io.StringIO(source).readline):
        if token.type == tokenize.COMMENT:
            comments.setdefault(token.start[0], token.string.lstrip("#").strip())
    classdef = ast.parse(source).body[0]
    out: dict[str, str] = {}
    for node in getattr(classdef, "body", []):
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            for line in range(node.lineno, (node.end_lineno or node.lineno) + 1):
                if line in comments:
                    out[node.target.id] = comments[line]
                    break
    return out


def field_docs(cls: type) -> dict[str, str]:
    """Every field's doc, the base classes' first (a subclass may document a field again)."""
    out: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if dataclasses.is_dataclass(klass):
            out.update({k: v for k, v in comment_fields(klass).items() if v})
            out.update({k: v for k, v in docstring_fields(klass).items() if v})
    return out


def _type_name(annotation: Any) -> str:
    """An annotation as written: "Optional[float]", "list[int]", "WarpConfig | None" (string annotations are kept
    as they are)."""
    if isinstance(annotation, str):
        return annotation
    if annotation is type(None):
        return "None"
    if isinstance(annotation, type):
        return annotation.__name__
    if isinstance(annotation, types.UnionType):
        return " | ".join(_type_name(arg) for arg in typing.get_args(annotation))
    return str(annotation).replace("typing.", "")


def _optional_section(annotation: Any) -> type | None:
    """The dataclass of an optional section (`WarpConfig | None`: on with a mapping, off with null), else None."""
    args = typing.get_args(annotation)
    if type(None) not in args:
        return None
    classes = [arg for arg in args if dataclasses.is_dataclass(arg)]
    return classes[0] if len(classes) == 1 and len(args) == 2 else None


def _lookup(tree: Any, key: str) -> tuple[bool, Any]:
    """(whether `tree` holds the dotted `key`, its value there)."""
    for part in key.split("."):
        if not isinstance(tree, dict) or part not in tree:
            return False, None
        tree = tree[part]
    return True, tree


def _default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
        return f.default_factory()  # type: ignore[misc]
    return None


def _summary(cls: type) -> str:
    doc = inspect.getdoc(cls) or ""
    return " ".join(doc.split("\n\n")[0].split())


def sections(cls: type = ExperimentConfig) -> list[SectionDoc]:
    """The reference's sections: the top-level keys, then each nested dataclass (depth first); an optional section
    (`X | None`) is a key of its parent and a section of its own, whose keys show X's defaults."""
    trees = {name: preset_overrides(name) for name in PRESET_NAMES}
    presets = {name: flatten(tree) for name, tree in trees.items()}
    out: list[SectionDoc] = []

    def walk(klass: type, prefix: str) -> None:
        hints = typing.get_type_hints(klass)
        docs = field_docs(klass)
        section = SectionDoc(prefix, klass, _summary(klass), [])
        out.append(section)
        nested = []
        for f in dataclasses.fields(klass):
            key = f"{prefix}.{f.name}" if prefix else f.name
            if dataclasses.is_dataclass(hints.get(f.name)):
                nested.append((hints[f.name], key))
                continue
            optional = _optional_section(hints.get(f.name))
            if optional is not None:  # the section's own key (null: off; a preset's mapping turns it on), then its keys
                values = {n: v for n, tree in trees.items() for held, v in [_lookup(tree, key)] if held}
                section.keys.append(KeyDoc(key, _type_name(hints[f.name]), None, values, docs.get(f.name, "")))
                nested.append((optional, key))
                continue
            default = _default(f)
            # A preset's value where it differs from the default (composed presets repeat their bases' values).
            values = {name: flat[key] for name, flat in presets.items() if key in flat and flat[key] != default}
            annotation = _type_name(f.type)
            section.keys.append(KeyDoc(key, annotation, default, values, docs.get(f.name, "")))
        for klass_, key in nested:
            walk(klass_, key)

    walk(cls, "")
    return out


def undocumented_keys(cls: type = ExperimentConfig) -> list[str]:
    """Config keys whose field has no doc (neither a docstring entry nor a line comment)."""
    return [k.key for s in sections(cls) for k in s.keys if not k.doc]


def _value(value: Any) -> str:
    return "`" + json.dumps(value) + "`"


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def render_reference(cls: type = ExperimentConfig) -> str:
    """The Markdown of docs/config.md."""
    lines = [
        "# Configuration reference",
        "",
        "Every key of an experiment config, generated from the config dataclasses by `make config-docs`",
        "(`python -m experiments.config_reference`); a test fails when this file is out of date.",
        "",
        "A config resolves as: structured defaults (the *default* column) <- the preset named by `preset`",
        f"(the *presets* column: {', '.join(PRESET_NAMES)}) <- the experiment YAML <- `key=value` overrides.",
        "`shape-edit config EXPERIMENT [key=value ...]` prints the result; an unknown key or a value of the",
        "wrong type is an error naming the key. Values are shown as JSON (`null` is None).",
    ]
    for section in sections(cls):
        if not section.keys:
            continue
        title = f"`{section.prefix}`" if section.prefix else "Top level"
        lines += ["", f"## {title} ({section.cls.__name__})", ""]
        if section.summary:
            lines += [_cell(section.summary), ""]
        lines += ["| key | type | default | presets | description |", "|---|---|---|---|---|"]
        for k in section.keys:
            presets = ", ".join(f"{name}: {_value(v)}" for name, v in k.presets.items())
            lines.append(f"| `{k.key}` | `{_cell(k.type)}` | {_value(k.default)} | {presets} | {_cell(k.doc)} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="write (or check) docs/config.md")
    parser.add_argument("--check", action="store_true", help="exit 1 when docs/config.md is out of date")
    parser.add_argument("--out", default=str(REFERENCE_PATH), help="where to write the reference")
    args = parser.parse_args(argv)
    text = render_reference()
    out = Path(args.out)
    if args.check:
        current = out.read_text() if out.is_file() else ""
        if current != text:
            print(f"{out} is out of date: run `make config-docs`", file=sys.stderr)
            return 1
        print(f"{out} is up to date")
        return 0
    atomic_write_text(out, text)
    print(f"wrote {out} ({sum(len(s.keys) for s in sections())} keys)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

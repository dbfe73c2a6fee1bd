"""Every input file's format as data: one pydantic schema each, exported as JSON Schema and as a
reference page (field, type, default, meaning with its unit), so the docs cannot drift from the
code that reads the files.

The description stage registers its four formats here; the controller data file's schema depends
on the law registry, so :mod:`modelgen.control` registers it (import it before listing formats).
``scripts/update-formats`` writes the shipped schemas (``description/schemas/``) and the reference
pages (``docs/formats/``); tests/test_formats.py fails when either is stale.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pydantic import BaseModel

SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"


@dataclass(frozen=True)
class Format:
    name: str  # description, controllers, study, plant, budgets
    pattern: str  # the file's name beside a description
    model: type[BaseModel]
    summary: str
    # the schema of the file as written, from the pydantic one (the description's [urdf] replaces
    # its chain tables)
    as_written: Callable[[dict[str, Any]], dict[str, Any]] = field(default=lambda s: s)


_FORMATS: dict[str, Format] = {}


def register_format(fmt: Format) -> Format:
    if fmt.name in _FORMATS:
        raise ValueError(f"format {fmt.name!r} registered twice")
    _FORMATS[fmt.name] = fmt
    return fmt


def formats() -> dict[str, Format]:
    """The registered formats, in registration order."""
    return dict(_FORMATS)


def json_schema(fmt: Format) -> dict[str, Any]:
    schema = fmt.as_written(fmt.model.model_json_schema())
    return {
        "$schema": SCHEMA_DIALECT,
        "$id": f"https://modelgen.invalid/schemas/{fmt.name}.schema.json",
        **{k: v for k, v in schema.items() if k != "title"},
        "title": f"modelgen {fmt.name} file ({fmt.pattern})",
    }


def schema_text(fmt: Format) -> str:
    return json.dumps(json_schema(fmt), indent=2, sort_keys=True) + "\n"


# ------------------------------------------------------------------------- reference pages


def _type(prop: dict[str, Any]) -> str:
    if "$ref" in prop:
        name = prop["$ref"].split("/")[-1]
        return f"table [{name}](#{name.lower()})"
    if "const" in prop:
        return f'"{prop["const"]}"'
    if "enum" in prop:
        return " \\| ".join(f'"{v}"' for v in prop["enum"])
    if "anyOf" in prop or "oneOf" in prop:
        parts = [_type(p) for p in prop.get("anyOf", prop.get("oneOf", [])) if p.get("type") != "null"]
        return " or ".join(parts) if parts else "null"
    t = prop.get("type")
    bounds = []
    for key, sym in (("minimum", ">="), ("exclusiveMinimum", ">"), ("maximum", "<="), ("exclusiveMaximum", "<")):
        if key in prop:
            bounds.append(f"{sym} {prop[key]:g}")
    suffix = f" ({', '.join(bounds)})" if bounds else ""
    if t == "array":
        items = prop.get("items", {})
        n = ""
        if "minItems" in prop and prop.get("minItems") == prop.get("maxItems"):
            n = f"{prop['minItems']} "
        elif "minItems" in prop:
            n = f">= {prop['minItems']} "
        return f"list of {n}{_type(items) if items else 'values'}"
    if t == "object":
        extra = prop.get("additionalProperties")
        if isinstance(extra, dict):
            return f"table of NAME = {_type(extra)}"
        return "table"
    names = {"number": "number", "integer": "integer", "string": "string", "boolean": "true/false"}
    return names.get(str(t), str(t)) + suffix


def _default(prop: dict[str, Any], required: bool) -> str:
    if required:
        return "required"
    if "default" not in prop or prop["default"] is None:
        return "optional"
    return "`" + json.dumps(prop["default"]) + "`"


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _refs(prop: dict[str, Any]) -> list[str]:
    """The tables a field's type names (through lists and unions)."""
    if "$ref" in prop:
        return [prop["$ref"].split("/")[-1]]
    out = []
    for key in ("items", "additionalProperties"):
        if isinstance(prop.get(key), dict):
            out += _refs(prop[key])
    for key in ("anyOf", "oneOf"):
        for p in prop.get(key, []):
            out += _refs(p)
    return out


def _object_table(title: str, obj: dict[str, Any], defs: dict[str, Any]) -> list[str]:
    lines = [f"### {title}", ""]
    if obj.get("description"):
        lines += [_cell(obj["description"]), ""]
    props = obj.get("properties", {})
    if not props:
        extra = obj.get("additionalProperties")
        if isinstance(extra, dict):
            lines += [f"Any names, each a {_type(extra)}.", ""]
        return lines
    required = set(obj.get("required", []))
    lines += ["| field | type | default | meaning |", "|---|---|---|---|"]
    for name, prop in props.items():
        meaning = prop.get("description", "")
        if not meaning:
            meaning = " ".join(defs.get(r, {}).get("description", "") for r in _refs(prop))
        lines.append(
            f"| `{name}` | {_cell(_type(prop))} | {_cell(_default(prop, name in required))} | {_cell(meaning)} |"
        )
    return lines + [""]


def reference_markdown(fmt: Format) -> str:
    """The format's reference page, generated from its JSON Schema."""
    schema = json_schema(fmt)
    lines = [
        f"# `{fmt.pattern}`: the {fmt.name} file",
        "",
        "<!-- generated by scripts/update-formats from the schema modelgen validates with; do not edit -->",
        "",
        fmt.summary,
        "",
        f"JSON Schema: `modelgen schema {fmt.name}` (shipped as `modelgen/description/schemas/{fmt.name}.schema.json`);"
        " an editor with a TOML language server (Taplo, Even Better TOML) validates with it through a"
        f" `#:schema` comment on the first line.",
        "",
    ]
    defs = schema.get("$defs", {})
    lines += _object_table("top level", schema, defs)
    for name, obj in defs.items():
        lines += _object_table(name, obj, defs)
    return "\n".join(lines).rstrip() + "\n"


def shipped_schema(name: str) -> dict[str, Any]:
    """The JSON Schema shipped in the package for format ``name``."""
    from importlib import resources

    return json.loads((resources.files("modelgen.description") / "schemas" / f"{name}.schema.json").read_text())


__all__ = ["Format", "formats", "json_schema", "reference_markdown", "register_format", "schema_text", "shipped_schema"]

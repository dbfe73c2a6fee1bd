"""One schema style for every input file: pydantic models, and one formatter that turns the first
validation error into a :class:`DescriptionError` (file, dotted field, problem, with a did-you-mean
hint for an unknown field). The description (description/robot.py) and the budget file use it."""

from __future__ import annotations

import typing
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, ValidationError

from modelgen.errors import DescriptionError, did_you_mean


class StrictModel(BaseModel):
    """A table of an input file: no unknown fields, no coercion, immutable."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, use_attribute_docstrings=True)


def _format_loc(loc: tuple, raw: dict) -> str:
    """('bodies', 2, 'inertia') -> 'bodies[2] (torso).inertia' using the item's name if it has one."""
    out = ""
    node: Any = raw
    for part in loc:
        if isinstance(part, str) and (part.startswith("literal[") or "[" in part and part.endswith("]")):
            continue  # the member of a union that failed (literal['x','y','z'], list[float]): not a field
        if isinstance(part, str) and isinstance(node, dict) and node.get("type") == part:
            continue  # the tag of a discriminated union's member (a transmission's type): not a field
        if isinstance(part, int):
            out += f"[{part}]"
            try:
                node = node[part]
                if isinstance(node, dict) and isinstance(node.get("name") or node.get("joint"), str):
                    out += f" ({node.get('name') or node.get('joint')})"
            except (IndexError, KeyError, TypeError):
                node = None
        else:
            out += ("." if out else "") + str(part)
            try:
                node = node[part]
            except (KeyError, TypeError, IndexError):
                node = None
    return out or "(top level)"


def _members(annotation: Any) -> list[type[BaseModel]]:
    """The schema classes an annotation holds (through list[...], X | None, Annotated[Union, ...])."""
    out: list[type[BaseModel]] = []
    stack = [annotation]
    while stack:
        a = stack.pop()
        if isinstance(a, type) and issubclass(a, BaseModel):
            out.append(a)
        else:
            stack.extend(typing.get_args(a))
    return out


def _tag(cls: type[BaseModel]) -> str | None:
    """A discriminated union member's tag (its ``type`` literal), or None."""
    field = cls.model_fields.get("type")
    args = typing.get_args(field.annotation) if field is not None else ()
    return str(args[0]) if typing.get_origin(field.annotation if field else None) is Literal and args else None


def _model_at(loc: tuple, root: type[BaseModel]) -> type[BaseModel] | None:
    """The schema class that holds the last field of a validation error's location (following a
    discriminated union by the tag in the location)."""
    cls: type[BaseModel] = root
    members: list[type[BaseModel]] = []
    for part in loc[:-1]:
        if isinstance(part, int):
            continue
        tagged = [m for m in members if _tag(m) == part]
        if tagged:
            cls, members = tagged[0], []
            continue
        field = cls.model_fields.get(str(part))
        if field is None:
            return None
        members = _members(field.annotation)
        if not members:
            return None
        cls = members[0]
    tagged = [m for m in members if _tag(m) == loc[-1]] if loc else []
    return tagged[0] if tagged else cls


def _noun(loc: tuple) -> str:
    """What the list at the start of a location holds: 'transmissions' -> 'transmission'."""
    first = next((str(p) for p in loc if isinstance(p, str)), "item")
    return first[:-1] if first.endswith("s") else first


def _member_tag(loc: tuple, root: type[BaseModel]) -> str | None:
    """The discriminated-union member in a location, as 'linear transmission', or None."""
    cls = _model_at(loc, root)
    tag = _tag(cls) if cls is not None else None
    return f"{tag} {_noun(loc)}" if tag is not None and tag in loc else None


def _pydantic_problem(err: Any, root: type[BaseModel]) -> str:
    kind = err["type"]
    loc = tuple(err.get("loc", ()))
    if kind in ("union_tag_invalid", "union_tag_not_found"):
        ctx = err.get("ctx", {})
        known = str(ctx.get("expected_tags", "")).replace("'", "")
        return f"unknown {_noun(loc)} type {ctx.get('tag')!r} (known: {known})"
    bounds = {"greater_than_equal": ("ge", ">="), "less_than_equal": ("le", "<="), "greater_than": ("gt", ">"),
              "less_than": ("lt", "<")}  # fmt: skip
    if kind in bounds:
        key, op = bounds[kind]
        return f"must be {op} {float(err.get('ctx', {}).get(key, 0.0)):g} (got {err.get('input')!r})"
    tag = _member_tag(loc, root)
    if kind == "missing":
        return "missing required field" + (f" for a {tag}" if tag else "")
    if kind == "extra_forbidden" and tag:
        return f"not used by a {tag}"
    if kind == "extra_forbidden":
        model = _model_at(loc, root)
        return "unknown field" + (
            did_you_mean(str(err["loc"][-1]), model.model_fields, list_known=False) if model else ""
        )
    if kind.endswith("_type") or kind.startswith("literal") or kind.endswith("_parsing"):
        got = err.get("input")
        shown = repr(got) if not isinstance(got, (dict, list)) else type(got).__name__
        return f"{err['msg'].lower()} (got {shown})"
    return err["msg"]


def validation_error(file: str, raw: Any, exc: ValidationError, root: type[BaseModel]) -> DescriptionError:
    """The first of ``exc``'s errors (validating ``raw`` as ``root``) as one line naming the field."""
    errors = exc.errors()
    # what is missing or unknown before what is out of range: the structure first
    first = next((e for e in errors if e["type"] in ("missing", "extra_forbidden")), errors[0])
    loc = tuple(first["loc"]) + (("type",) if first["type"].startswith("union_tag") else ())
    return DescriptionError(
        file, _format_loc(loc, raw if isinstance(raw, dict) else {}), _pydantic_problem(first, root)
    )


__all__ = ["StrictModel", "validation_error"]

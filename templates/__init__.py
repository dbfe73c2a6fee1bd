"""The Jinja2 templates modelgen renders, shipped inside the package as ``modelgen.templates``.

``c/``: the firmware package and the C closed loop; ``bare_metal/``: the budget and PIL harnesses
and the start-up code and linker script rendered from a firmware target's data; ``report/``: the
report pages.
"""

from __future__ import annotations

from collections.abc import Callable
from importlib import resources
from importlib.resources.abc import Traversable

import jinja2

KINDS = ("c", "bare_metal", "report")


def c_comment_text(value: object) -> str:
    """Any text made safe inside a C block comment: it cannot close the comment, open another,
    continue a line or start a preprocessor directive (so no user text can become C)."""
    text = "".join(ch if ch.isprintable() else " " for ch in str(value)).replace("\\", "/")
    while "*/" in text or "/*" in text or "//" in text:
        text = text.replace("*/", "* /").replace("/*", "/ *").replace("//", "/ /")
    return text


def environment(kind: str, autoescape: bool | Callable[[str | None], bool] = False) -> jinja2.Environment:
    """The one Jinja environment factory: strict undefined names, trailing newlines kept."""
    if kind not in KINDS:
        raise ValueError(f"unknown template folder {kind!r} (known: {', '.join(KINDS)})")
    env = jinja2.Environment(
        loader=jinja2.PackageLoader("modelgen.templates", kind),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        trim_blocks=False,
        lstrip_blocks=False,
        autoescape=autoescape,
    )
    env.filters["ctext"] = c_comment_text
    return env


def resource(kind: str, name: str) -> Traversable:
    """A file shipped beside the templates."""
    return resources.files("modelgen.templates") / kind / name

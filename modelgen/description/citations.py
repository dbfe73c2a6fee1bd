"""Which texts may cite the thesis, and the one filter that takes its citations out.

The laws, models and checks carry the thesis's equation numbers in their summaries, because the
built-in robots are the thesis's and a reader of their reports checks against it. Another robot's
generated package and report must not point its reader to equations of a document about someone
else's arm, so every text written for it goes through :func:`without_citations`.
"""

from __future__ import annotations

import re

# a parenthetical that cites: "(eq. 33)", "(eq. 27-30)", "(thesis chapters 5-6)",
# "(modelling notes, decision 10)", "(figures 57-58)", "(thesis eq. 96 and the rigid-average family)"
_CITING_PARENTHETICAL = re.compile(
    r"\s*\((?:[^()]*?\b(?:eqs?\.|thesis|MODELLING\.md|modelling notes|decision \d+|figures? \d+|table \d+|section \d)"
    r"[^()]*)\)",
    re.IGNORECASE,
)
# "thesis eq. 96: " or "eq. 96: " leading a definition
_CITING_PREFIX = re.compile(r"\b(?:thesis |the thesis's )?eqs?\. \d+(?:-\d+)?:\s*", re.IGNORECASE)
# the simplified model the thesis numbers 96 is named eq96 in every robot's family
_EQ96 = re.compile(r"\b(?:thesis )?eq\. 96\b", re.IGNORECASE)
_SPRINTA_EXAMPLE = re.compile(r"\s*\([^()]*\bSPRINTA\b[^()]*\)")
# what no other robot's text may still hold after the filter (tests look for it)
CITATION = re.compile(r"\beqs?\. ?\d|\bthesis\b|\bSPRINTA\b|decision \d", re.IGNORECASE)


def without_citations(text: str) -> str:
    """``text`` without the thesis's equation, figure and decision numbers and SPRINTA examples."""
    text = _CITING_PARENTHETICAL.sub("", text)
    text = _SPRINTA_EXAMPLE.sub("", text)
    text = _CITING_PREFIX.sub("", text)
    return _EQ96.sub("eq96", text)


def cited(text: str, cites_thesis: bool) -> str:
    """``text`` as a robot's outputs print it: as written for a thesis robot, else without citations."""
    return text if cites_thesis else without_citations(text)


__all__ = ["CITATION", "cited", "without_citations"]

"""The model-accuracy and controller report (HTML with embedded figures, Markdown, JSON)."""

from modelgen.report.document import Report, build_report

__all__ = ["Report", "build_report"]

"""The `modelgen` command line: one group (cli/common.py), its commands by stage in the modules
beside it. Errors are one line on stderr and a non-zero exit, never a traceback."""

from modelgen.cli import (  # noqa: F401  (register)
    build_commands,
    identify_commands,
    model_commands,
    run_commands,
    study_commands,
)
from modelgen.cli.common import main

__all__ = ["main"]

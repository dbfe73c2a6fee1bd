"""Writing results: a file or a whole folder appears complete or not at all."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from modelgen.errors import ModelgenError


def write_file_atomically(text: str, path: Path) -> None:
    """Write one file through a temporary sibling, so a reader never sees half of it."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(text)
        tmp.replace(path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise ModelgenError(f"{path}: could not write: {exc.strerror or exc}") from None


def write_tree_atomically(files: dict[str, bytes], out_dir: Path) -> None:
    """Write ``files`` into ``out_dir``: into a temporary sibling first, then swapped in whole.

    On any error nothing in ``out_dir`` changes.
    """
    out_dir = Path(out_dir)
    parent = out_dir.resolve().parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ModelgenError(f"{out_dir}: cannot create the parent folder: {exc.strerror or exc}") from None
    if out_dir.exists() and not out_dir.is_dir():
        raise ModelgenError(f"{out_dir}: exists and is not a folder")
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=parent))
    old = None
    try:
        for name, data in sorted(files.items()):
            path = tmp / name
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
            os.chmod(path, 0o644)
        os.chmod(tmp, 0o755)
        if out_dir.exists():
            old = parent / f".{out_dir.name}.old-{os.getpid()}"
            os.replace(out_dir, old)
        os.replace(tmp, out_dir)
    except OSError as exc:
        if old is not None and not out_dir.exists():
            os.replace(old, out_dir)
            old = None
        raise ModelgenError(f"{out_dir}: could not write the package: {exc.strerror or exc}") from None
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)

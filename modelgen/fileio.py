"""Writing results: a file or a whole folder appears complete or not at all."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

from modelgen.errors import ModelgenError


def cache_root() -> Path:
    """Where modelgen keeps what it can rebuild (compiled plants, stored runs): $MODELGEN_CACHE, else
    ~/.cache/modelgen."""
    return Path(os.environ.get("MODELGEN_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "modelgen"))


def content_hash(files: dict[str, bytes]) -> str:
    """SHA-256 of a set of named files (names and bytes, in name order)."""
    h = hashlib.sha256()
    for name in sorted(files):
        h.update(name.encode() + b"\0" + files[name] + b"\0")
    return h.hexdigest()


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


MARKER = ".modelgen-output"
MARKER_TEXT = b"This folder was written by modelgen, which may replace it whole; nothing else in it is kept.\n"
STALE_AFTER_S = 3600.0  # a temporary sibling this old belongs to a run that was killed


def written_by_modelgen(folder: Path) -> bool:
    """Whether modelgen may replace ``folder``: it is empty, carries modelgen's marker, or is a
    package, build or report an earlier modelgen wrote (its manifest, summary or report names
    modelgen as the generator)."""
    try:
        entries = list(folder.iterdir())
    except OSError:
        return False
    if not entries or (folder / MARKER).is_file():
        return True
    # folders written before the marker existed: a package, a build and a report name their generator
    for name, generator in (
        ("manifest.json", lambda d: d.get("generator", {})),
        ("summary.json", lambda d: d.get("generator", "")),
        ("report.json", lambda d: d.get("provenance", {}).get("generator", "")),
    ):
        try:
            data = json.loads((folder / name).read_text())
            if isinstance(data, dict) and "modelgen" in generator(data):
                return True
        except (OSError, ValueError, AttributeError, TypeError):
            continue
    return False


def clean_stale_siblings(target: Path, age_s: float = STALE_AFTER_S) -> list[Path]:
    """Remove modelgen's own temporary siblings of ``target`` left by a killed run (by name and age)."""
    removed: list[Path] = []
    now = time.time()
    try:
        siblings = list(target.parent.glob(f".{target.name}.modelgen-*"))
    except OSError:
        return removed
    for s in siblings:
        try:
            if s.is_dir() and not s.is_symlink() and now - s.stat().st_mtime > age_s:
                shutil.rmtree(s)
                removed.append(s)
        except OSError:
            pass
    return removed


def clean_stale_temporaries(age_s: float = 24 * 3600.0) -> list[Path]:
    """Remove modelgen's own folders in the system temporary folder (``modelgen-*``) older than a day."""
    removed: list[Path] = []
    now = time.time()
    for s in Path(tempfile.gettempdir()).glob("modelgen-*"):
        try:
            if s.is_dir() and not s.is_symlink() and s.stat().st_uid == os.getuid() and now - s.stat().st_mtime > age_s:
                shutil.rmtree(s)
                removed.append(s)
        except OSError:
            pass
    return removed


def write_tree_atomically(files: dict[str, bytes], out_dir: Path) -> None:
    """Write ``files`` into ``out_dir``: into a temporary sibling first, then swapped in whole.

    ``out_dir`` is replaced only if modelgen wrote it (:func:`written_by_modelgen`); a symbolic
    link is followed, not replaced. On any error nothing in ``out_dir`` changes.
    """
    given = Path(out_dir)
    try:
        target = given.resolve() if given.is_symlink() else given.absolute()
        parent = target.parent
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ModelgenError(f"{given}: cannot create the folder: {exc.strerror or exc}") from None
    if target.exists() and not target.is_dir():
        raise ModelgenError(f"{given}: exists and is not a folder")
    if target.exists() and not written_by_modelgen(target):
        raise ModelgenError(
            f"{given}: is a folder modelgen did not write (no {MARKER} marker); refusing to "
            f"replace it: give a new or empty folder"
        )
    clean_stale_siblings(target)
    old = None
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.modelgen-new-", dir=parent))
    except OSError as exc:
        raise ModelgenError(f"{given}: cannot write there: {exc.strerror or exc}") from None
    try:
        for name, data in sorted({**files, MARKER: MARKER_TEXT}.items()):
            path = tmp / name
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
            os.chmod(path, 0o644)
        os.chmod(tmp, 0o755)
        if target.exists():
            old = parent / f".{target.name}.modelgen-old-{os.getpid()}"
            os.replace(target, old)
        os.replace(tmp, target)
    except OSError as exc:
        if old is not None and not target.exists():
            os.replace(old, target)
            old = None
        raise ModelgenError(f"{given}: could not write: {exc.strerror or exc}") from None
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)

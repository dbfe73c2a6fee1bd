"""Writing results: a file or a whole folder appears complete or not at all."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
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


def _fault(step: str) -> None:
    """A fault-injection point for the tests of the swap (MODELGEN_FAULT=swap:STEP:kill|interrupt)."""
    spec = os.environ.get("MODELGEN_FAULT", "")
    if spec.startswith(f"swap:{step}:"):
        if spec.endswith(":kill"):
            os._exit(137)  # as SIGKILL would: no finally, no cleanup
        raise KeyboardInterrupt


def _journal(target: Path) -> Path:
    return target.parent / f".{target.name}.modelgen-swap"


def recover_swap(target: Path) -> None:
    """Finish or undo a swap of ``target`` that a killed run left half done, from its journal (the
    two sibling names, written before the first rename): ``target`` ends with the old content or the
    new one, never neither, and the siblings the journal names are removed."""
    journal = _journal(target)
    try:
        entry = json.loads(journal.read_text())
        new, old = target.parent / entry["new"], target.parent / entry["old"]
    except (OSError, ValueError, KeyError, TypeError):
        return
    for name in (new, old):  # only siblings of modelgen's own naming, as the journal says
        if name.parent != target.parent or not name.name.startswith(f".{target.name}.modelgen-"):
            return
    if not target.exists():
        # the old content if the swap had moved it aside, else the new one (the journal is written
        # only once every new file is: a folder it names is whole)
        for candidate in (old, new):
            if candidate.is_dir() and not candidate.is_symlink():
                os.replace(candidate, target)
                break
    for leftover in (new, old):
        if leftover.is_dir() and not leftover.is_symlink():
            shutil.rmtree(leftover, ignore_errors=True)
    journal.unlink(missing_ok=True)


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
    recover_swap(target)  # a killed run's half-done swap of this folder, from its journal
    old = None
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.modelgen-new-", dir=parent))
    except OSError as exc:
        raise ModelgenError(f"{given}: cannot write there: {exc.strerror or exc}") from None
    journal = _journal(target)
    try:
        for name, data in sorted({**files, MARKER: MARKER_TEXT}.items()):
            path = tmp / name
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
            os.chmod(path, 0o644)
        os.chmod(tmp, 0o755)
        if target.exists():
            old = parent / f".{target.name}.modelgen-old-{os.getpid()}"
        # the journal first: a run killed between the two renames is finished by the next one
        write_file_atomically(json.dumps({"new": tmp.name, "old": (old or tmp).name}), journal)
        _fault("journal")
        if old is not None:
            os.replace(target, old)
        _fault("renamed_old")
        os.replace(tmp, target)
        _fault("renamed_new")
    except BaseException as exc:
        # an error or an interrupt between the renames: the old content goes back in place
        if old is not None and not target.exists() and old.exists():
            os.replace(old, target)
            old = None
        if isinstance(exc, OSError):
            raise ModelgenError(f"{given}: could not write: {exc.strerror or exc}") from None
        raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
        if old is not None and target.exists():
            shutil.rmtree(old, ignore_errors=True)
        if target.exists() and not tmp.exists() and (old is None or not old.exists()):
            journal.unlink(missing_ok=True)

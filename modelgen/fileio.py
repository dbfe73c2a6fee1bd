"""Writing results: a file or a whole folder appears complete or not at all."""

from __future__ import annotations

import fnmatch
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


def stored_value(kind: str, key: str) -> object | None:
    """What :func:`store_value` kept under ``cache_root()/kind/key``, or None (absent, or unreadable:
    the caller computes it again)."""
    import pickle

    try:
        with open(cache_root() / kind / f"{key}.pickle", "rb") as f:
            return pickle.load(f)
    except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ValueError, TypeError, ImportError):
        return None


def store_value(kind: str, key: str, value: object, kept: int | None = None) -> None:
    """Keep ``value`` for the next run under ``cache_root()/kind/key`` (written whole or not at all;
    a cache that cannot be written costs the next run the computation, nothing else); with ``kept``,
    only that many of the kind's newest values stay."""
    import pickle

    folder = cache_root() / kind
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{key[:12]}-", suffix=".pickle")
    except OSError:
        return
    try:
        with os.fdopen(fd, "wb") as f:
            pickle.dump(value, f)
        os.replace(tmp, folder / f"{key}.pickle")
        if kept is not None:
            for old in sorted(folder.glob("*.pickle"), key=lambda p: p.stat().st_mtime)[:-kept]:
                old.unlink(missing_ok=True)
    except OSError:
        pass
    finally:
        Path(tmp).unlink(missing_ok=True)


def code_fingerprint() -> str:
    """SHA-256 of modelgen's own code and templates (cached per process): part of the key of every
    stored result, so that a changed modelgen never reuses what an older one computed."""
    global _FINGERPRINT
    if _FINGERPRINT is None:
        import modelgen
        import modelgen.templates

        h = hashlib.sha256()
        for root in (Path(modelgen.__file__).parent, Path(modelgen.templates.__file__).parent):
            for f in sorted(x for x in root.rglob("*") if x.is_file() and "__pycache__" not in x.parts):
                h.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
        _FINGERPRINT = h.hexdigest()
    return _FINGERPRINT


_FINGERPRINT: str | None = None


def content_hash(files: dict[str, bytes]) -> str:
    """SHA-256 of a set of named files (names and bytes, in name order)."""
    h = hashlib.sha256()
    for name in sorted(files):
        h.update(name.encode() + b"\0" + files[name] + b"\0")
    return h.hexdigest()


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _sidecar(path: Path) -> Path:
    return path.parent / f".{path.name}.modelgen"


def _write_exclusively(data: bytes, path: Path) -> None:
    """``data`` into ``path`` through a temporary sibling created exclusively (O_EXCL, a fresh random
    name: never through a name someone planted, a symbolic link included), then renamed over it."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _enclosing_marker(path: Path) -> tuple[Path, dict] | None:
    """The folder modelgen wrote around ``path`` and its marker, when that marker's listing is where
    ``path``'s content is recorded (not in a subfolder it carries over, not a marker without a
    listing)."""
    for root in list(path.parents)[: MAX_MARKER_DEPTH + 1]:
        if (root / MARKER).is_file():
            try:
                entry = _marker_entry((root / MARKER).read_bytes())
            except (OSError, ValueError, KeyError, TypeError):
                return None
            rel = path.relative_to(root).as_posix()
            return None if any(rel.startswith(f"{k}/") for k in entry["kept"]) else (root, entry)
    return None


def _marker_entry(raw: bytes) -> dict:
    """A listing marker's fields, checked (ValueError, KeyError or TypeError for anything else)."""
    entry = json.loads(raw)
    entry["files"] = dict(entry["files"])
    entry["products"] = [str(p) for p in entry["products"]]
    entry["kept"] = [str(k) for k in entry["kept"]]
    return entry


def _hashes(listed: object) -> list[str]:
    return [str(h) for h in listed] if isinstance(listed, list) else [str(listed)]


def file_written_by_modelgen(path: Path) -> bool:
    """Whether modelgen may replace the file ``path``: the marker of the folder modelgen wrote around
    it lists its current content, or (elsewhere) its sidecar ``.NAME.modelgen``, which modelgen writes
    beside every single file it writes, does; so a user's file of the same name, or one edited
    since, is never replaced."""
    try:
        current = _sha256(path.read_bytes())
        enclosing = _enclosing_marker(path)
        if enclosing is not None:
            root, entry = enclosing
            listed = entry["files"].get(path.relative_to(root).as_posix())
            return listed is not None and current in _hashes(listed)
        entry = json.loads(_sidecar(path).read_text())
        return isinstance(entry, dict) and current in _hashes(entry.get("sha256", []))
    except (OSError, ValueError):
        return False


def _record_content(path: Path, hashes: list[str]) -> None:
    """Record that modelgen wrote ``path`` with one of ``hashes``: in the enclosing folder's marker
    (which then still lists exactly what the folder holds), else in the file's sidecar."""
    enclosing = _enclosing_marker(path)
    if enclosing is None:
        _write_exclusively(json.dumps({"written_by": "modelgen", "sha256": hashes}).encode(), _sidecar(path))
        return
    root, entry = enclosing
    files = {**entry["files"], path.relative_to(root).as_posix(): hashes if len(hashes) > 1 else hashes[0]}
    _write_exclusively(_marker_bytes({**entry, "files": dict(sorted(files.items()))}), root / MARKER)


def write_file_atomically(text: str | bytes, path: Path) -> None:
    """Write one file through a temporary sibling, so a reader never sees half of it. An existing
    file is replaced only if modelgen wrote it and nobody changed it since
    (:func:`file_written_by_modelgen`); a symbolic link is followed, not replaced."""
    given = Path(path)
    data = text.encode() if isinstance(text, str) else text
    try:
        target = given.resolve() if given.is_symlink() else given.absolute()
        target.parent.mkdir(parents=True, exist_ok=True)
        if target.exists() or target.is_symlink():
            if not target.is_file():
                raise ModelgenError(f"{given}: exists and is not a regular file; not replaced")
            if not file_written_by_modelgen(target):
                raise ModelgenError(
                    f"{given}: exists and modelgen did not write it (or it was changed since: its content is "
                    f"not the one modelgen recorded); not replaced: move it away or give another file"
                )
        previous = [_sha256(target.read_bytes())] if target.exists() else []
        # both contents are recorded while the file is replaced: a run killed in between leaves a
        # file that is still recognised as modelgen's
        _record_content(target, previous + [_sha256(data)])
        _write_exclusively(data, target)
        _record_content(target, [_sha256(data)])
    except OSError as exc:
        raise ModelgenError(f"{given}: could not write: {exc.strerror or exc}") from None


MARKER = ".modelgen-output"
# the marker before it listed the files (modelgen 0.x): still modelgen's own content
_LEGACY_MARKER_TEXT = b"This folder was written by modelgen, which may replace it whole; nothing else in it is kept.\n"
# what a generated package's own Makefile and a CMake build inside it make: replaced with the package
PACKAGE_PRODUCTS = ("*.o", "*.a", "*.so", "*.d", "*.elf", "*.map", "bench", "build/*", "CMakeFiles/*")


def marker_text(files: dict[str, bytes], products: tuple[str, ...] = (), keep: tuple[str, ...] = ()) -> bytes:
    """The marker of a folder holding ``files``: every file's SHA-256 (so that a user's file added
    or a file edited since is seen), the patterns of what the folder's own build makes, and the
    subfolders carried over from one write to the next."""
    entry = {
        "written_by": "modelgen, which replaces this folder whole only while it holds exactly what is listed here",
        "products": list(products),
        "kept": list(keep),
        "files": {name: _sha256(data) for name, data in sorted(files.items())},
    }
    return _marker_bytes(entry)


def _marker_bytes(entry: dict) -> bytes:
    return (json.dumps(entry, indent=1) + "\n").encode()


def foreign_content(folder: Path, keep: tuple[str, ...] = ()) -> str | None:
    """Why modelgen may not replace ``folder`` (None: it may): the first file in it that its marker
    (or the marker of a folder modelgen wrote around it: a build's report/) does not list with that
    content, or the reason there is no valid marker. An empty folder is free, and so is a folder
    without a marker that holds only the subfolders ``keep`` names (carried over: a build's stored
    study records, written before the first build) with files modelgen wrote there and their
    sidecars."""
    folder = Path(folder).absolute()
    try:
        present = sorted(p for p in folder.rglob("*") if p.is_file() or p.is_symlink())
        if not present and not any(folder.iterdir()):
            return None
    except OSError as exc:
        return f"cannot be read ({exc.strerror or exc})"
    for root in (folder, *list(folder.parents)[:MAX_MARKER_DEPTH]):
        if (root / MARKER).is_file():
            why = _unlisted(root, present, folder)
            return why if root == folder or why is None else f"{why} (listed in {root / MARKER})"
    if keep and present and all(_kept_single_file(folder, p, keep) for p in present):
        return None
    return f"has no {MARKER} marker"


def _kept_single_file(folder: Path, path: Path, keep: tuple[str, ...]) -> bool:
    """Whether ``path`` lies in one of the carried-over subfolders ``keep`` and is a file modelgen
    wrote there as a single file (its sidecar lists its content) or such a file's sidecar."""
    rel = path.relative_to(folder).as_posix()
    if path.is_symlink() or not any(rel.startswith(f"{k}/") for k in keep):
        return False
    name = path.name
    if name.startswith(".") and name.endswith(".modelgen"):
        return (path.parent / name[1 : -len(".modelgen")]).is_file()
    return file_written_by_modelgen(path)


MAX_MARKER_DEPTH = 4  # how far up an enclosing marker is looked for


def _unlisted(root: Path, present: list[Path], folder: Path) -> str | None:
    """The first of ``present`` (files under ``folder``, inside ``root``) that ``root``'s marker does not
    list with its content, products and carried-over subfolders allowed."""
    try:
        raw = (root / MARKER).read_bytes()
    except OSError as exc:
        return f"its {MARKER} cannot be read ({exc.strerror or exc})"
    if raw == _LEGACY_MARKER_TEXT:
        return None
    try:
        entry = _marker_entry(raw)
        listed, products, kept = entry["files"], entry["products"], entry["kept"]
    except (ValueError, KeyError, TypeError):
        return f"its {MARKER} is not a marker modelgen wrote"
    # a folder modelgen wrote inside this one (`modelgen report` into a build's report/) has its own marker
    nested = sorted({p.parent for p in present if p.name == MARKER and p.parent != root}, key=lambda d: len(d.parts))
    inner: list[str] = []
    for sub in nested:
        if any(sub.is_relative_to(root / d) for d in inner):
            continue
        why = _unlisted(sub, [p for p in present if p.is_relative_to(sub)], sub)
        if why is not None:
            return f"{sub.relative_to(folder).as_posix()}/: {why}" if sub != folder else why
        inner.append(sub.relative_to(root).as_posix())
    for path in present:
        name = path.relative_to(root).as_posix()
        if path.parent == root and path.name == MARKER or any(name.startswith(f"{k}/") for k in kept + inner):
            continue
        shown = path.relative_to(folder).as_posix()
        if name in listed:
            try:
                same = not path.is_symlink() and _sha256(path.read_bytes()) in _hashes(listed[name])
            except OSError:
                same = False
            if not same:
                return f"{shown} was changed since modelgen wrote it"
        elif not any(fnmatch.fnmatch(name, p) or fnmatch.fnmatch(path.name, p) for p in products):
            return f"{shown} was not written by modelgen"
    return None


def written_by_modelgen(folder: Path) -> bool:
    """Whether modelgen may replace ``folder``: it is empty, or its marker lists exactly what it holds
    (:func:`foreign_content`); never by a name pattern or a field a JSON file may carry."""
    return foreign_content(folder) is None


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


def write_tree_atomically(
    files: dict[str, bytes], out_dir: Path, products: tuple[str, ...] = (), keep: tuple[str, ...] = ()
) -> None:
    """Write ``files`` into ``out_dir``: into a temporary sibling first, then swapped in whole.

    ``out_dir`` is replaced only if modelgen wrote it and it holds nothing else (:func:`foreign_content`;
    ``products``: patterns of what the folder's own build makes, replaced with it); the subfolders
    named in ``keep`` (stored study records) are carried over from the old content. A symbolic link
    is followed, not replaced. On any error nothing in ``out_dir`` changes.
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
    why = foreign_content(target, keep) if target.exists() else None
    if why is not None:
        raise ModelgenError(
            f"{given}: modelgen did not write this folder as it is ({why}); refusing to replace it: "
            "give a new or empty folder"
        )
    recover_swap(target)  # a killed run's half-done swap of this folder, from its journal
    old = None
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.modelgen-new-", dir=parent))
    except OSError as exc:
        raise ModelgenError(f"{given}: cannot write there: {exc.strerror or exc}") from None
    journal = _journal(target)
    try:
        for name, data in sorted({**files, MARKER: marker_text(files, products, keep)}.items()):
            path = tmp / name
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
            os.chmod(path, 0o644)
        for sub in keep:  # copied, not moved: the old folder stays whole until the swap
            if (target / sub).is_dir() and not (target / sub).is_symlink() and not (tmp / sub).exists():
                shutil.copytree(target / sub, tmp / sub, symlinks=True)
        os.chmod(tmp, 0o755)
        if target.exists():
            # an empty folder of a fresh name, which the rename replaces: never a name someone planted
            old = Path(tempfile.mkdtemp(prefix=f".{target.name}.modelgen-old-", dir=parent))
        # the journal first: a run killed between the two renames is finished by the next one
        _write_exclusively(json.dumps({"new": tmp.name, "old": (old or tmp).name}).encode(), journal)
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

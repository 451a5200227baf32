"""Typed output folders: every folder rcmarm writes says what it holds, and rcmarm replaces
or deletes only folders of its own, of the same kind.

A folder rcmarm writes (a run, a scene run, a workspace or port study, a study's Zarr store)
holds a marker, :data:`MARKER` (``rcmarm.json``: ``{"kind": ..., "rcmarm_version": ...,
"format": 1}``), written first (a study's Zarr store: the ``kind`` in its group attributes,
written with the group). Before anything is written into, or replaces, a folder,
:func:`check_folder` reads its marker: a folder of another kind, or one that is not empty and
holds no marker (a folder rcmarm did not write), is refused with :class:`OutputFolderError`
(one line in the CLI, exit 2) and left untouched.

A folder replaced as a whole (:func:`stage` then :func:`swap_in`) is written into a hidden
stage ``.NAME.XXXXXXXX.tmp`` beside it, locked (``flock`` on the folder) while its writer
lives; the folder it replaces is renamed to ``.NAME.XXXXXXXX.old`` and removed, its
marker last. A writer killed (SIGKILL, a power cut) leaves such a stage behind:
:func:`clean_stale` (run by the next write beside it) removes every stage and old copy of
rcmarm's own (a marker, no live writer holding its lock), and nothing else.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import shutil
import signal
import stat
import tempfile
import threading
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

from ._version import __version__
from .exceptions import OutputFolderError

__all__ = ["MARKER", "KINDS", "folder_kind", "check_folder", "claim_folder", "claimed",
           "write_marker",
           "stage", "swap_in", "clean_stale", "remove_tree", "signals_deferred",
           "replaced_whole", "atomic_file", "atomic_write", "set_default_mode"]

#: The marker file of every folder rcmarm writes.
MARKER = "rcmarm.json"
#: The kinds of folders rcmarm writes.
KINDS = ("run", "scene-run", "workspace", "ports", "workspace-store", "ports-store", "plan",
         "plan-store", "plan-part-store")
#: The largest marker read [bytes].
_MAX_MARKER = 1 << 16


def _read_json(p: Path, limit: int) -> object:
    """A small JSON file: a regular file only, opened without blocking (a FIFO does not hang),
    at most ``limit`` bytes; None if it is none of these or not JSON."""
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | os.O_NOFOLLOW)
        with os.fdopen(fd, "rb") as f:
            st = os.fstat(f.fileno())
            if not stat.S_ISREG(st.st_mode) or st.st_size > limit:
                return None
            return json.loads(f.read(limit + 1)[:limit])
    except (OSError, ValueError, UnicodeDecodeError):
        return None


#: A study's Zarr store: the kind in its group attributes -> the folder kind.
_STORE_KINDS = {"workspace": "workspace-store", "ports": "ports-store", "plan": "plan-store",
                "plan-part": "plan-part-store"}


def _marker_kind(d: Path) -> str | None:
    """The kind the marker of folder ``d`` names (``rcmarm.json``; for a study's Zarr store,
    the ``kind`` of its ``zarr.json`` attributes); None without a marker; OutputFolderError
    for a marker that is not one (a link to a device, not JSON, no kind)."""
    p = d / MARKER
    if not os.path.lexists(p):
        z = d / "zarr.json"
        if not os.path.lexists(z):
            return None
        obj = _read_json(z, 64 << 20)
        attrs = obj.get("attributes") if isinstance(obj, dict) else None
        kind = attrs.get("kind") if isinstance(attrs, dict) else None
        return _STORE_KINDS.get(kind) if isinstance(kind, str) else None
    obj = _read_json(p, _MAX_MARKER)
    if not isinstance(obj, dict) or not isinstance(obj.get("kind"), str):
        raise OutputFolderError(f"{p}: not a rcmarm folder marker (no 'kind'); the folder is "
                                "not replaced: choose another output folder")
    return obj["kind"]


def folder_kind(path: str | os.PathLike) -> str | None:
    """The kind of output folder ``path`` holds (``"run"``, ``"workspace"``...; see
    :data:`KINDS`); ``""`` for an empty folder; None when absent or not written by rcmarm."""
    d = Path(path)
    if not d.is_dir():
        return None
    kind = _marker_kind(d)
    if kind is None:
        return "" if not any(d.iterdir()) else None
    return kind


def check_folder(path: str | os.PathLike, kind: str, what: str = "output folder") -> bool:
    """Check that ``path`` may be written as a folder of ``kind``: absent, empty, or holding
    the marker of that kind. Returns whether it exists.

    Raises:
        OutputFolderError: a file, a folder of another kind, or a folder that is not empty and
            holds no marker (rcmarm did not write it): nothing there is touched.
    """
    d = Path(path)
    if not os.path.lexists(d):
        return False
    if d.is_symlink() or not d.is_dir():
        raise OutputFolderError(f"{what} {d} exists and is not a folder: not replaced; choose "
                                "another output folder")
    try:
        found = _marker_kind(d)
        empty = found is None and not any(d.iterdir())
    except OSError as e:
        raise OutputFolderError(f"{what} {d}: cannot read it: {e.strerror or e}") from None
    if found == kind or empty:
        return True
    if found is None:
        raise OutputFolderError(f"{what} {d} is not empty and was not written by rcmarm (no "
                                f"{MARKER}): not replaced; choose another output folder")
    raise OutputFolderError(f"{what} {d} holds a rcmarm {found} ({MARKER}), not a {kind}: not "
                            "replaced; choose another output folder")


def write_marker(d: str | os.PathLike, kind: str) -> Path:
    """Write the marker of a folder of ``kind`` into ``d`` (whole: a temporary file, then
    rename)."""
    if kind not in KINDS:
        raise OutputFolderError(f"unknown output folder kind {kind!r}; valid: "
                                f"{', '.join(KINDS)}")
    p = Path(d) / MARKER
    tmp = p.with_name(f".{MARKER}.{uuid.uuid4().hex[:8]}.tmp")
    tmp.write_text(json.dumps({"kind": kind, "rcmarm_version": __version__, "format": 1}) + "\n")
    os.replace(tmp, p)
    return p


def claim_folder(path: str | os.PathLike, kind: str, what: str = "output folder") -> Path:
    """A folder written in place (a study's folder, a scene run): checked
    (:func:`check_folder`), created if absent, its marker written first. Returns it."""
    d = Path(path)
    check_folder(d, kind, what)
    try:
        d.mkdir(parents=True, exist_ok=True)
        if _marker_kind(d) != kind:
            write_marker(d, kind)
    except OSError as e:
        raise OutputFolderError(f"cannot create {what} {d}: {e.strerror or e}") from None
    return d


@contextmanager
def claimed(path: str | os.PathLike, kind: str, what: str = "output folder") -> Iterator[Path]:
    """:func:`claim_folder` for the block; if the block raises and the folder was new and
    still holds only its marker, it is removed (a refused parameter leaves no folder)."""
    d = Path(path)
    new = not os.path.lexists(d)
    out = claim_folder(d, kind, what)
    try:
        yield out
    except BaseException:
        try:
            if new and [p.name for p in out.iterdir()] == [MARKER]:
                remove_tree(out)
        except OSError:
            pass
        raise


def remove_tree(d: str | os.PathLike) -> None:
    """Remove a folder of rcmarm's own, its marker last (a removal cut short leaves a folder
    that :func:`clean_stale` still recognises)."""
    d = Path(d)
    try:
        entries = list(d.iterdir())
    except FileNotFoundError:
        return
    for e in entries:
        if e.name == MARKER:
            continue
        if e.is_dir() and not e.is_symlink():
            shutil.rmtree(e, ignore_errors=True)
        else:
            try:
                e.unlink()
            except FileNotFoundError:
                pass
    try:
        (d / MARKER).unlink()
    except FileNotFoundError:
        pass
    try:
        os.rmdir(d)
    except OSError:
        shutil.rmtree(d, ignore_errors=True)


def _is_stale_name(name: str, base: str) -> bool:
    if not name.startswith(f".{base}."):
        return False
    mid = name[len(base) + 2:]
    for suffix in (".tmp", ".old"):
        if mid.endswith(suffix) and len(mid) > len(suffix):
            return True
    return False


def clean_stale(out: str | os.PathLike) -> list[Path]:
    """Remove the stages (``.NAME.*.tmp``) and old copies (``.NAME.*.old``) of rcmarm's own
    beside ``out`` that no live writer holds: a folder with a marker whose lock is free. A
    folder without a marker is not rcmarm's (or is a stage an instant old) and is left alone.
    Returns the folders removed."""
    o = Path(os.path.abspath(out))
    removed: list[Path] = []
    try:
        names = os.listdir(o.parent)
    except OSError:
        return removed
    for name in names:
        if not _is_stale_name(name, o.name):
            continue
        d = o.parent / name
        if d.is_symlink() or not d.is_dir():
            continue
        try:
            if _marker_kind(d) is None:
                continue  # not rcmarm's (or a stage an instant old)
        except OutputFolderError:
            continue
        try:
            fd = os.open(d, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW)
        except OSError:
            continue
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as e:
                if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
                    continue  # a live writer's stage
                raise
            remove_tree(d)
            removed.append(d)
        finally:
            os.close(fd)
    return removed


class Stage:
    """A hidden stage beside an output folder (:func:`stage`): the folder ``path``, locked
    while the stage is open."""

    def __init__(self, path: Path, fd: int):
        self.path = path
        self._fd = fd

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


def stage(out: str | os.PathLike, kind: str, marker: bool = True) -> Stage:
    """A new hidden stage ``.NAME.XXXXXXXX.tmp`` beside ``out``, locked (``flock`` on the
    folder) while it is open, holding the marker of ``kind`` (``marker=False``: a Zarr store,
    whose group attributes name its kind) (stale stages of earlier writers are removed first,
    :func:`clean_stale`)."""
    o = Path(os.path.abspath(out))
    d: Path | None = None
    try:
        o.parent.mkdir(parents=True, exist_ok=True)
        clean_stale(o)
        d = Path(tempfile.mkdtemp(prefix=f".{o.name}.", suffix=".tmp", dir=o.parent))
        fd = os.open(d, os.O_RDONLY | os.O_DIRECTORY)
        fcntl.flock(fd, fcntl.LOCK_EX)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(d, 0o777 & ~umask)
        if marker:
            write_marker(d, kind)
    except BaseException as e:  # a signal included: the stage goes with it
        if d is not None:
            shutil.rmtree(d, ignore_errors=True)
        if isinstance(e, OSError):
            raise OutputFolderError(f"cannot create output folder {out}: "
                                    f"{e.strerror or e}") from None
        raise
    return Stage(d, fd)


@contextmanager
def signals_deferred() -> Iterator[None]:
    """SIGINT and SIGTERM held back for the block and delivered after it (a swap of two
    folders is not cut in the middle). Python handlers, not a signal mask: a process-directed
    signal that a mask would divert to another thread (a worker pool's, a progress bar's)
    still waits. Main thread only (where Python handles signals); elsewhere a no-op."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list[int] = []
    sigs = (signal.SIGINT, signal.SIGTERM)
    old = {s: signal.getsignal(s) for s in sigs}

    def hold(signum: int, frame: object) -> None:
        got.append(signum)

    for s in sigs:
        signal.signal(s, hold)
    try:
        yield
    finally:
        for s in sigs:
            signal.signal(s, old[s])
        for num in dict.fromkeys(got):
            sig = signal.Signals(num)
            h = old[sig]
            if callable(h):
                h(num, None)
            elif h == signal.SIG_DFL and sig == signal.SIGINT:
                raise KeyboardInterrupt
            elif h == signal.SIG_DFL:
                signal.raise_signal(sig)


def swap_in(st: Stage, out: str | os.PathLike, kind: str) -> None:
    """Put the complete stage in the place of ``out`` (absent, empty or of ``kind``; checked
    again under the lock): renames in one parent folder under an exclusive lock on it (so
    concurrent writers take turns), SIGINT and SIGTERM deferred; the folder replaced is
    removed, its marker last. The stage is closed."""
    o = Path(os.path.abspath(out))
    parent = o.parent
    fd = os.open(parent, os.O_RDONLY)
    try:
        with signals_deferred():
            fcntl.flock(fd, fcntl.LOCK_EX)
            old = None
            if check_folder(o, kind):
                old = parent / f".{o.name}.{uuid.uuid4().hex[:8]}.old"
                if _marker_kind(o) is None:  # an empty folder: mark it as ours before
                    write_marker(o, kind)
                os.rename(o, old)
            try:
                os.rename(st.path, o)
            except BaseException:
                if old is not None:
                    os.rename(old, o)
                raise
            st.close()
            if old is not None:
                remove_tree(old)
    finally:
        st.close()
        os.close(fd)  # releases the lock


# ---------------------------------------------------------------- files written whole
def set_default_mode(path: str | os.PathLike, mode: int = 0o666) -> None:
    """Give a file (or folder: ``mode=0o777``) made by mkstemp/mkdtemp (private) the mode a
    plain ``open``/``mkdir`` would (umask)."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, mode & ~umask)


class Staged:
    """What :func:`replaced_whole` gives the block: ``dir``, a private scratch folder beside
    the destination, and ``path``, what replaces the destination when the block ends (by
    default ``dir / NAME``; a writer that makes a folder of its own may point it elsewhere in
    ``dir``)."""

    def __init__(self, d: Path, name: str):
        self.dir = d
        self.path = d / name


@contextmanager
def replaced_whole(path: str | os.PathLike) -> Iterator[Staged]:
    """Write ``path`` (a file, or a folder) whole or not at all, with writers that take a path
    (not a file object): the block writes it at ``staged.path``, in a new private folder in
    ``path``'s folder, which replaces ``path`` (``os.replace``; a folder there is removed
    first) once the block ends; if the block raises (SIGTERM too, under the CLI) the scratch
    folder is removed and ``path`` is left as it was. The one helper behind
    :func:`atomic_file` and the ROS bags' writer."""
    p = Path(path)
    tmp = Path(tempfile.mkdtemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent))
    try:
        st = Staged(tmp, p.name)
        yield st
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        os.replace(st.path, p)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


@contextmanager
def atomic_file(path: str | os.PathLike, mode: str = "wb") -> Iterator[IO]:
    """A file written whole or not at all (:func:`replaced_whole`): the block writes a file
    in a scratch folder beside ``path``, which replaces ``path`` once it is complete and on
    disk; if the block raises, ``path`` is left as it was."""
    with replaced_whole(path) as st:
        with (open(st.path, mode) if "b" in mode
              else open(st.path, mode, newline="", encoding="utf-8")) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())


def atomic_write(path: str | os.PathLike, data: bytes | str) -> Path:
    """Write a file whole or not at all (:func:`atomic_file`)."""
    raw = data.encode() if isinstance(data, str) else data
    with atomic_file(path, "wb") as f:
        f.write(raw)
    return Path(path)

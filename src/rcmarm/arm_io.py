"""Reading model files safely: bounded reads of regular files, and TOML.

Shared by the URDF parser, the arm description, the mesh reader and the CLI. A file is checked
before it is opened (it must be a regular file, not a folder, a FIFO or a device, and at most
``limit`` bytes), opened without blocking, checked again, and read up to the limit only: a FIFO
does not hang, ``/dev/zero`` or a 50 GB sparse file is not read into memory.
"""

from __future__ import annotations

import os
import stat
import sys
from pathlib import Path

from .exceptions import RcmarmError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["MAX_MODEL_BYTES", "MAX_MESH_BYTES", "read_bytes_limited", "read_text_limited",
           "read_toml_table"]

#: Largest model file read (a URDF, an arm description, a controller parameter file) [bytes].
MAX_MODEL_BYTES = 64 << 20
#: Largest mesh file read [bytes].
MAX_MESH_BYTES = 256 << 20


def _mib(n: int) -> str:
    return f"{n / (1 << 20):.0f} MiB"


def read_bytes_limited(path: str | os.PathLike, what: str, limit: int,
                       error: type[RcmarmError] = RcmarmError) -> bytes:
    """The content of a regular file of at most ``limit`` bytes.

    Raises:
        ``error`` (an :class:`RcmarmError`) naming ``what`` and the file: not found, a folder,
        not a regular file (FIFO, device, socket: refused before opening), larger than
        ``limit``, or unreadable.
    """
    p = Path(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise error(f"{what} not found: {p}") from None
    except (OSError, ValueError) as e:  # ValueError: an embedded NUL byte
        raise error(f"{what}: cannot read {p}: {getattr(e, 'strerror', None) or e}") from None
    if stat.S_ISDIR(st.st_mode):
        raise error(f"{what}: cannot read {p}: it is a folder, not a file")
    if not stat.S_ISREG(st.st_mode):
        raise error(f"{what}: cannot read {p}: not a regular file (a FIFO, device or socket); "
                    "refused")
    if st.st_size > limit:
        raise error(f"{what}: {p} has {st.st_size} bytes, above the limit of {_mib(limit)}; "
                    "refused")
    try:
        # O_NONBLOCK: should the path have become a FIFO since the stat, open does not wait.
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0))
    except OSError as e:
        raise error(f"{what}: cannot read {p}: {e.strerror or e}") from None
    with os.fdopen(fd, "rb") as f:
        if not stat.S_ISREG(os.fstat(f.fileno()).st_mode):
            raise error(f"{what}: cannot read {p}: not a regular file; refused")
        try:
            data = f.read(limit + 1)
        except OSError as e:
            raise error(f"{what}: cannot read {p}: {e.strerror or e}") from None
    if len(data) > limit:
        raise error(f"{what}: {p} is larger than the limit of {_mib(limit)}; refused")
    return data


def read_text_limited(path: str | os.PathLike, what: str, limit: int,
                      error: type[RcmarmError] = RcmarmError) -> str:
    """A UTF-8 text file of at most ``limit`` bytes (:func:`read_bytes_limited`), or ``error``
    naming the file and the first byte that is not UTF-8."""
    data = read_bytes_limited(path, what, limit, error)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise error(f"{what}: {path}: not UTF-8 text ({e.reason} at byte {e.start})") from None


def read_toml_table(path: str | os.PathLike, what: str,
                    error: type[RcmarmError] = RcmarmError) -> dict:
    """Read a TOML file (at most :data:`MAX_MODEL_BYTES`) into a dict; ``error`` naming the
    file and the problem (not found, not a regular file, too large, not UTF-8, malformed,
    nested too deeply)."""
    p = Path(path)
    text = read_text_limited(p, what, MAX_MODEL_BYTES, error)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise error(f"{what}: {p}: malformed TOML: {e}") from None
    except RecursionError:  # tomllib recurses into nested arrays and inline tables
        raise error(f"{what}: {p}: arrays or inline tables nested too deeply") from None

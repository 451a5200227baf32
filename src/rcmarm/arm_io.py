"""Reading files safely: bounded reads of regular files, zip archives checked before they are
decompressed, and TOML.

Shared by every reader of rcmarm: the URDF parser, the arm description, the mesh reader, the
run, recipe and scene-run readers, the studies' stores and tables, the target and offset lists,
the CLI. A file is checked
before it is opened (it must be a regular file, not a folder, a FIFO or a device, and at most
``limit`` bytes), opened without blocking, checked again, and read up to the limit only: a FIFO
does not hang, ``/dev/zero`` or a 50 GB sparse file is not read into memory.
"""

from __future__ import annotations

import os
import stat
import sys
from pathlib import Path
from typing import IO, BinaryIO

from .exceptions import RcmarmError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["MAX_MODEL_BYTES", "MAX_MESH_BYTES", "MAX_ZIP_RATIO", "ZIP_RATIO_FLOOR",
           "open_regular", "check_zip", "read_bytes_limited", "read_text_limited",
           "read_toml_table"]

#: Largest model file read (a URDF, an arm description, a controller parameter file) [bytes].
MAX_MODEL_BYTES = 64 << 20
#: Largest mesh file read [bytes].
MAX_MESH_BYTES = 256 << 20
#: The largest ratio of declared to compressed bytes of a zip archive (an ``.npz``) above
#: :data:`ZIP_RATIO_FLOOR` declared bytes. deflate reaches about 1032:1 on constant data; a
#: run's arrays of floats compress 1.5-20:1, its all-zero series more: a large archive of
#: mostly constant data is refused rather than decompressed.
MAX_ZIP_RATIO = 200.0
#: Declared bytes below which any ratio is accepted (small archives of zeros are common).
ZIP_RATIO_FLOOR = 64 << 20


def _mib(n: int) -> str:
    return f"{n / (1 << 20):.0f} MiB" if n >= 1 << 20 else f"{n} bytes"


def open_regular(path: str | os.PathLike, what: str, limit: int,
                 error: type[RcmarmError] = RcmarmError) -> BinaryIO:
    """A regular file of at most ``limit`` bytes, open for reading (binary; the caller closes
    it): the one gate every file rcmarm reads passes (a model, a run's summary and arrays, a
    recipe, a scene, a study's table or store, a list of targets).

    The path is checked before it is opened (not found, a folder, a FIFO, device or socket, a
    link to ``/dev/zero``: refused before opening; larger than ``limit``: refused), opened
    without blocking (should it have become a FIFO since, ``open`` does not wait) and checked
    again on the open file.

    Raises:
        ``error`` (an :class:`RcmarmError`) naming ``what`` and the file.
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
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0))
    except OSError as e:
        raise error(f"{what}: cannot read {p}: {e.strerror or e}") from None
    f = os.fdopen(fd, "rb")
    try:
        st = os.fstat(f.fileno())
        if not stat.S_ISREG(st.st_mode):
            raise error(f"{what}: cannot read {p}: not a regular file; refused")
        if st.st_size > limit:
            raise error(f"{what}: {p} is larger than the limit of {_mib(limit)}; refused")
    except BaseException:
        f.close()
        raise
    return f


def read_bytes_limited(path: str | os.PathLike, what: str, limit: int,
                       error: type[RcmarmError] = RcmarmError) -> bytes:
    """The content of a regular file of at most ``limit`` bytes (:func:`open_regular`).

    Raises:
        ``error`` (an :class:`RcmarmError`) naming ``what`` and the file: not found, a folder,
        not a regular file (FIFO, device or socket: refused before opening), larger than
        ``limit``, or unreadable.
    """
    p = Path(path)
    with open_regular(p, what, limit, error) as f:
        try:
            data = f.read(limit + 1)
        except OSError as e:
            raise error(f"{what}: cannot read {p}: {e.strerror or e}") from None
    if len(data) > limit:
        raise error(f"{what}: {p} is larger than the limit of {_mib(limit)}; refused")
    return data


def check_zip(f: IO[bytes], what: str, limit: int, error: type[RcmarmError] = RcmarmError,
              max_ratio: float = MAX_ZIP_RATIO) -> int:
    """Check a zip archive (an ``.npz``) from its directory alone, before anything is
    decompressed: the sizes its members declare add up to at most ``limit`` bytes, and, above
    :data:`ZIP_RATIO_FLOOR` bytes, at most ``max_ratio`` times their compressed size (a
    decompression bomb: a few MB declaring GB). Returns the declared size. ``error`` naming
    ``what`` otherwise, or for a file that is not a zip archive."""
    import zipfile

    try:
        with zipfile.ZipFile(f) as z:
            infos = z.infolist()
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as e:
        raise error(f"{what}: not a readable zip archive ({e})") from None
    total = sum(i.file_size for i in infos)
    packed = sum(i.compress_size for i in infos)
    if total > limit:
        raise error(f"{what}: the archive declares {total} bytes, above the limit of "
                    f"{_mib(limit)} (not decompressed)")
    if total > ZIP_RATIO_FLOOR and total > max_ratio * max(packed, 1):
        raise error(f"{what}: the archive declares {total} bytes from {packed} compressed, a "
                    f"ratio above {max_ratio:g} (a decompression bomb?); refused")
    f.seek(0)
    return total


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

"""Zarr stores of the studies, written whole or not at all.

A store is a Zarr (v3) group folder: one array per result and the study's metadata in the
group's attributes. It is written into a new folder beside the destination, which then takes
the destination's place (the old one, if any, is renamed away first and removed after), so an
interrupted write never leaves a mix of two studies.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._optional import require
from ..exceptions import StudyError

__all__ = ["write_store", "read_store"]


def write_store(path: str | os.PathLike, arrays: Mapping[str, NDArray[Any]],
                attrs: Mapping[str, Any], chunks: tuple[int, ...] | None = None) -> Path:
    """Write ``arrays`` and ``attrs`` (JSON-ready) as a Zarr group at ``path`` (a folder),
    replacing what was there only once the new store is complete."""
    with require("study", "writing a study's Zarr store", needs="zarr"):
        import zarr
    dest = Path(path)
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}.", suffix=".tmp", dir=dest.parent))
    try:
        root = zarr.open_group(str(tmp), mode="w")
        for name, a in arrays.items():
            a = np.ascontiguousarray(a)
            want = chunks if chunks is not None and len(chunks) == a.ndim else a.shape
            ch: tuple[int, ...] = tuple(max(1, min(int(c), int(s)))
                                        for c, s in zip(want, a.shape, strict=True))
            arr = root.create_array(name, shape=a.shape, dtype=a.dtype,
                                    chunks=ch if ch else "auto", overwrite=True)
            arr[...] = a
        root.attrs.update(dict(attrs))
        old = None
        if dest.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{dest.name}.", suffix=".old",
                                        dir=dest.parent))
            os.rmdir(old)
            os.replace(dest, old)
        os.replace(tmp, dest)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return dest


def read_store(path: str | os.PathLike) -> tuple[dict[str, NDArray[Any]], dict[str, Any]]:
    """The arrays and attributes of a store written by :func:`write_store`."""
    with require("study", "reading a study's Zarr store", needs="zarr"):
        import zarr
    p = Path(path)
    if not p.is_dir():
        raise StudyError(f"no study store at {p}")
    try:
        root = zarr.open_group(str(p), mode="r")
        arrays = {name: np.asarray(a[...]) for name, a in root.arrays()}
        attrs = dict(root.attrs)
    except (FileNotFoundError, KeyError, ValueError) as e:
        raise StudyError(f"{p} is not a study store: {e}") from None
    return arrays, attrs

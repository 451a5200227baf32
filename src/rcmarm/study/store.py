"""Zarr stores of the studies, written whole or not at all.

A store is a Zarr (v3) group folder: one array per result and the study's metadata in the
group's attributes. It is written into a new folder beside the destination, which then takes
the destination's place (the old one, if any, is renamed away first and removed after), so an
interrupted write never leaves a mix of two studies.

A store is verified end to end (issue #23.2). As it is written, every chunk of every array is
digested (BLAKE2b-128 of its raw bytes, C order) and, for the ``count`` array, its sample count
(the chunk's sum) recorded, with each array's shape, dtype and chunk shape and a digest of the
other attributes (``blocks``, ``n_samples``, ``outside``...), in the attribute ``integrity``.
:func:`read_store` checks all of it before it returns: a chunk missing (a ``cp`` or ``rsync``
cut short), substituted (another store's), truncated or with a flipped byte, an attribute
edited, is refused with :class:`~rcmarm.StoreIntegrityError` naming the chunk
(``count[1,0,2]``) or the attribute, in one line. A store without the record (written by an
rcmarm before it) is refused too: it cannot be checked.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
import shutil
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._optional import require
from ..exceptions import StoreIntegrityError, StudyError

__all__ = ["write_store", "read_store", "INTEGRITY_FORMAT"]

#: The format of the ``integrity`` attribute.
INTEGRITY_FORMAT = 1


def _digest(a: NDArray[Any]) -> str:
    return hashlib.blake2b(np.ascontiguousarray(a).tobytes(), digest_size=16).hexdigest()


def _attrs_digest(attrs: Mapping[str, Any]) -> str:
    """A digest of the attributes but ``integrity`` (canonical JSON)."""
    body = json.dumps({k: v for k, v in attrs.items() if k != "integrity"}, sort_keys=True,
                      separators=(",", ":"), allow_nan=True)
    return hashlib.blake2b(body.encode(), digest_size=16).hexdigest()


def _chunk_slices(shape: tuple[int, ...], chunks: tuple[int, ...]
                  ) -> Iterator[tuple[str, tuple[slice, ...]]]:
    """Each chunk's key ``"i,j,k"`` and its slices, in C order."""
    grid = [range(-(-s // c)) if s else range(0) for s, c in zip(shape, chunks, strict=True)]
    for idx in itertools.product(*grid):
        yield (",".join(map(str, idx)),
               tuple(slice(i * c, min((i + 1) * c, s))
                     for i, c, s in zip(idx, chunks, shape, strict=True)))


def _integrity(arrays: Mapping[str, NDArray[Any]], chunks: Mapping[str, tuple[int, ...]],
               attrs: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {"format": INTEGRITY_FORMAT, "attrs": _attrs_digest(attrs),
                           "arrays": {}}
    for name, a in arrays.items():
        ch = chunks[name]
        rec: dict[str, Any] = {"shape": list(a.shape), "dtype": a.dtype.str,
                               "chunks": list(ch), "digests": {}}
        if name == "count":
            rec["samples"] = {}
        for key, sl in _chunk_slices(a.shape, ch):
            part = a[sl]
            rec["digests"][key] = _digest(part)
            if name == "count":
                rec["samples"][key] = int(part.sum())
        out["arrays"][name] = rec
    return out


def write_store(path: str | os.PathLike, arrays: Mapping[str, NDArray[Any]],
                attrs: Mapping[str, Any], chunks: tuple[int, ...] | None = None) -> Path:
    """Write ``arrays`` and ``attrs`` (JSON-ready, with the study's ``kind``) as a Zarr group
    at ``path`` (a folder), replacing what was there only once the new store is complete, and
    only a store of the same kind (:class:`~rcmarm.OutputFolderError` otherwise: a run
    folder, a store of another study kind, a folder rcmarm did not write)."""
    from ..outdir import check_folder, stage, swap_in

    with require("study", "writing a study's Zarr store", needs="zarr"):
        import zarr
    dest = Path(os.path.abspath(path))
    kind = f"{attrs.get('kind')}-store"
    check_folder(dest, kind, "study store")
    st = stage(dest, kind, marker=False)
    try:
        # the kind first: a stage cut short is recognised as rcmarm's (outdir.clean_stale)
        root = zarr.create_group(str(st.path), overwrite=True,
                                 attributes={"kind": attrs.get("kind")})
        written: dict[str, NDArray[Any]] = {}
        chunk_of: dict[str, tuple[int, ...]] = {}
        for name, a in arrays.items():
            a = np.ascontiguousarray(a)
            want = chunks if chunks is not None and len(chunks) == a.ndim else a.shape
            ch: tuple[int, ...] = tuple(max(1, min(int(c), int(s)))
                                        for c, s in zip(want, a.shape, strict=True))
            arr = root.create_array(name, shape=a.shape, dtype=a.dtype,
                                    chunks=ch if ch else "auto", overwrite=True)
            arr[...] = a
            written[name] = a
            chunk_of[name] = tuple(int(c) for c in arr.chunks)
        meta = {k: v for k, v in dict(attrs).items() if k != "integrity"}
        root.attrs.update({**meta, "integrity": _integrity(written, chunk_of, meta)})
        swap_in(st, dest, kind)
    except BaseException:
        st.close()
        shutil.rmtree(st.path, ignore_errors=True)
        raise
    return dest


def _verify(p: Path, root: Any, attrs: Mapping[str, Any]) -> dict[str, NDArray[Any]]:
    """The arrays of the store, each chunk checked against the record (:func:`_integrity`)."""
    rec = attrs.get("integrity")
    if not isinstance(rec, dict) or rec.get("format") != INTEGRITY_FORMAT \
            or not isinstance(rec.get("arrays"), dict):
        raise StoreIntegrityError(f"{p}: the store holds no checksums (written by an older "
                                  "rcmarm, or its attributes were replaced): it cannot be "
                                  "verified; run the study again", "integrity")
    if rec.get("attrs") != _attrs_digest(attrs):
        raise StoreIntegrityError(f"{p}: the store's attributes (blocks, n_samples, "
                                  "outside, ...) differ from those written with its chunks: "
                                  "edited or forged; refused", "attributes")
    try:
        members = {name: a for name, a in root.arrays()}
    except Exception as e:  # noqa: BLE001 - an array's metadata damaged
        raise StoreIntegrityError(f"{p}: an array's metadata is unreadable "
                                  f"({type(e).__name__}); refused", "metadata") from None
    out: dict[str, NDArray[Any]] = {}
    for name, r in rec["arrays"].items():
        if name not in members:
            raise StoreIntegrityError(f"{p}: the array {name!r} is missing", name)
        z = members[name]
        shape, chunks = tuple(r["shape"]), tuple(r["chunks"])
        if tuple(z.shape) != shape or np.dtype(z.dtype).str != r["dtype"] \
                or tuple(z.chunks) != chunks:
            raise StoreIntegrityError(f"{p}: the array {name!r} is {z.shape} {z.dtype} in "
                                      f"chunks of {z.chunks}, written as {shape} {r['dtype']} "
                                      f"in chunks of {chunks}", name)
        a = np.empty(shape, dtype=np.dtype(r["dtype"]))
        digests, samples = r["digests"], r.get("samples")
        for key, sl in _chunk_slices(shape, chunks):
            where = f"{name}[{key}]"
            chunk_file = p / name / "c" / key.replace(",", "/")
            if key not in digests:
                raise StoreIntegrityError(f"{p}: chunk {where} has no recorded checksum", where)
            try:
                part = np.asarray(z[sl])
            except Exception as e:  # noqa: BLE001 - a damaged chunk fails in any codec
                raise StoreIntegrityError(f"{p}: chunk {where} is unreadable (truncated or "
                                          f"damaged: {type(e).__name__}); refused",
                                          where) from None
            if _digest(part) != digests[key]:
                why = "missing" if not chunk_file.exists() else "changed or substituted"
                raise StoreIntegrityError(f"{p}: chunk {where} is {why} (its checksum "
                                          "differs from the one written); refused", where)
            if samples is not None and int(part.sum()) != samples.get(key):
                raise StoreIntegrityError(f"{p}: chunk {where} holds {int(part.sum())} "
                                          f"samples, {samples.get(key)} were written", where)
            a[sl] = part
        out[name] = a
    extra = sorted(set(members) - set(rec["arrays"]))
    if extra:
        raise StoreIntegrityError(f"{p}: arrays {', '.join(extra)} were not written with the "
                                  "store", extra[0])
    return out


#: The largest file of a store read (a chunk, or an array's metadata) [bytes].
MAX_STORE_FILE_BYTES = 2 << 30


def _check_tree(p: Path) -> None:
    """Every entry of the store a folder or a regular file of at most
    :data:`MAX_STORE_FILE_BYTES` (no FIFO to hang on, no link to a device), before Zarr opens
    any of it."""
    import stat

    for top, dirs, files in os.walk(p, followlinks=False):
        for name in dirs + files:
            f = Path(top) / name
            try:
                st = f.stat()  # a link is followed: what Zarr would open
            except OSError as e:
                raise StoreIntegrityError(f"{p}: {f.relative_to(p)} is unreadable "
                                          f"({e.strerror or e})", str(f.relative_to(p))) \
                    from None
            if stat.S_ISDIR(st.st_mode):
                if f.is_symlink():
                    raise StoreIntegrityError(f"{p}: {f.relative_to(p)} is a link to a "
                                              "folder; refused", str(f.relative_to(p)))
                continue
            if not stat.S_ISREG(st.st_mode):
                raise StoreIntegrityError(f"{p}: {f.relative_to(p)} is not a regular file (a "
                                          "FIFO, device or socket); refused",
                                          str(f.relative_to(p)))
            if st.st_size > MAX_STORE_FILE_BYTES:
                raise StoreIntegrityError(f"{p}: {f.relative_to(p)} has {st.st_size} bytes, "
                                          "above the limit for a chunk; refused",
                                          str(f.relative_to(p)))


def read_store(path: str | os.PathLike) -> tuple[dict[str, NDArray[Any]], dict[str, Any]]:
    """The arrays and attributes of a store written by :func:`write_store`, every chunk
    verified (StoreIntegrityError naming the chunk or attribute that does not match; StudyError
    for a folder that is not a store)."""
    with require("study", "reading a study's Zarr store", needs="zarr"):
        import zarr
    p = Path(path)
    if not p.is_dir():
        raise StudyError(f"no study store at {p}")
    _check_tree(p)
    z = p / "zarr.json"
    try:
        if not z.is_file() or z.is_symlink() or z.stat().st_size > (64 << 20):
            raise StudyError(f"{p} is not a study store (no regular zarr.json of at most "
                             "64 MiB)")
        root = zarr.open_group(str(p), mode="r")
        attrs = dict(root.attrs)
    except StudyError:
        raise
    except Exception as e:  # noqa: BLE001 - malformed metadata fails in many ways
        raise StudyError(f"{p} is not a readable study store: {type(e).__name__}: "
                         f"{' '.join(str(e).split())[:200]}") from None
    return _verify(p, root, attrs), attrs

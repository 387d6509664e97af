"""Files on disk at the bottom of the pipeline: SHA-256 digests, atomic writes, free-space checks, and where the
caches live (imported by every stage; it imports no other ymlab module).

Every file is written under a temporary name beside its final one and renamed when complete
(:func:`atomic_path`), so a killed process never leaves a partial file under a real name.

Caches (fTetWild meshes, FEM responses) live under :data:`CACHE_ROOT`: ``$YMLAB_CACHE`` if set, else
``data/cache`` of the checkout ymlab runs from, else ``~/.cache/ymlab`` for an installed package. A cache
entry that cannot be read is recomputed, with a warning naming it (:func:`read_cache_entry`): a cache holds
nothing that cannot be made again.
"""
from __future__ import annotations

import contextlib
import hashlib
import os
import warnings
from pathlib import Path

import numpy as np


def file_sha256(path: str | Path) -> str:
    """SHA-256 (hex) of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def arrays_sha256(arrays: dict) -> str:
    """SHA-256 (hex) of named arrays: each name, dtype, shape and bytes, in sorted order of the names (what a
    shard records of itself as ``arrays_sha256``)."""
    h = hashlib.sha256()
    for k in sorted(arrays):
        a = np.ascontiguousarray(arrays[k])
        h.update(f"{k}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


class DiskFull(ValueError):
    """Too little free space to write a file; the message (one line) names the disk, the free and the needed space."""


def check_free_space(path: str | Path, need_bytes: int, what: str) -> None:
    """Raise :class:`DiskFull` unless the file system of ``path`` (or its nearest existing parent) has ``need_bytes``
    free (plus 1 MB for the file system's own records)."""
    import shutil

    where = Path(path)
    while not where.exists() and where != where.parent:
        where = where.parent
    free = shutil.disk_usage(where).free
    if free < need_bytes + (1 << 20):
        raise DiskFull(f"{where}: the disk is full: {free / 1e6:.1f} MB free, and {what} needs up to {need_bytes / 1e6:.1f} MB; "
                       "free some space and run again")


def _default_cache_root() -> Path:
    checkout = Path(__file__).resolve().parent.parent
    if (checkout / "pyproject.toml").exists() and (checkout / "ymlab").is_dir():
        return checkout / "data" / "cache"
    return Path.home() / ".cache" / "ymlab"


#: root of every cache ymlab keeps (read once, at import)
CACHE_ROOT = Path(os.environ["YMLAB_CACHE"]).expanduser() if os.environ.get("YMLAB_CACHE") else _default_cache_root()


@contextlib.contextmanager
def atomic_path(path: str | Path):
    """A temporary path beside ``path`` (hidden, same suffix) to write to; renamed onto ``path`` when the block
    ends without an error, removed when it raises."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def is_temporary(path: Path) -> bool:
    """Whether ``path`` is a temporary file of :func:`atomic_path` (an interrupted write)."""
    return path.name.startswith(".") and ".tmp" in path.name


def read_cache_entry(path: Path, load):
    """``load(path)``, or None when there is no entry or it cannot be read (then it is removed, with a warning)."""
    if not path.exists():
        return None
    try:
        return load(path)
    except Exception as exc:  # noqa: BLE001 - any unreadable entry is recomputed
        warnings.warn(f"{path}: damaged cache entry ({type(exc).__name__}: {exc}); recomputing it", RuntimeWarning, stacklevel=3)
        path.unlink(missing_ok=True)
        return None


def cached(cache_dir: str | Path | None, key: str, make, load, save):
    """``make()``, cached as ``<cache_dir>/<key>.npz`` (``cache_dir`` None: always made): an entry that exists is
    loaded with ``load(path)``, one that cannot be read is made again (:func:`read_cache_entry`), and a new
    value is written with ``save(value, path)`` through :func:`atomic_path`."""
    if cache_dir is None:
        return make()
    path = Path(cache_dir) / f"{key}.npz"
    hit = read_cache_entry(path, load)
    if hit is not None:
        return hit
    value = make()
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        save(value, tmp)
    return value

"""Files on disk: the dataset folder's layout (its one owner), atomic writes, and where caches live.

A dataset folder holds

- ``dataset.json``: the :class:`ymlab.dataset.DatasetConfig` it was made with (and a format tag);
- ``meshes/<object>.npz`` and ``grasps/<object>.h5``: the exact meshes and grasps every worker uses;
- ``shards/<object>_g<grasp>.h5``: one HDF5 shard per (object, grasp) with its samples: the scalars of
  :data:`SCALARS`, the pads' forces, and the two depth images as uint16 in units of ``depth_resolution_m``
  (0: nothing seen), chunked per image and compressed; force traces optionally;
- ``index.csv``: one row per sample (object, grasp id, E, ν, force, distances, shard and row);
- ``checksums.sha256``: the SHA-256 of every shard file and of ``index.csv`` as they were written
  (``sha256sum -c`` reads it), checked on resume, whenever the index is read, before training and by
  ``python -m ymlab verify``, which also compares every index row with its shard's own scalars;
- in each shard, ``arrays_sha256``: the SHA-256 of its arrays (:func:`arrays_sha256`), so a shard whose
  checksum was never recorded (finished after an interrupt) or was removed is checked before one is recorded;
- ``.lock`` while a ``generate`` writes the folder (an ``fcntl`` lock with its PID; a second run is refused; a
  killed run's lock is released by the kernel).

Every file is written atomically (:func:`ymlab.files.atomic_path`), and a dataset keeps its own copy of every mesh
it was made with. The low-level helpers (digests, atomic writes, caches) live in :mod:`ymlab.files`, below the
meshes and grasps this module reads; their names are offered here too.
"""
from __future__ import annotations

import contextlib
import json
import os
import socket
from pathlib import Path

import numpy as np

from .configs import DatasetConfig, config_hash
from .files import (CACHE_ROOT, DiskFull, arrays_sha256, atomic_path, cached, check_free_space, file_sha256,  # noqa: F401 - offered here too
                    is_temporary, read_cache_entry)

FORMAT = "ymlab-dataset-1"
SHARD_FORMAT = "ymlab-shard-1"
#: per-sample scalars of a shard (and columns of the index): SI units as named
SCALARS = ("sample", "E_pa", "nu", "force_n", "static_force_n", "distance_initial_m", "distance_final_m", "squeeze_final_m")
DEPTH_KEYS = ("depth_initial", "depth_final")
CHECKSUMS = "checksums.sha256"
INDEX_NAME = "index.csv"
LOCK = ".lock"
#: the columns of the index that repeat a shard's own values (checked against them by :meth:`DatasetFolder.check_index`)
INDEX_SHARD_COLUMNS = SCALARS


class FolderLocked(RuntimeError):
    """Another live process holds the folder's lock."""


class DatasetFolder:
    """A dataset folder (see the module docstring): its configuration, index, shards, meshes and grasps."""

    def __init__(self, path: str | Path):
        self.path = Path(path)

    def __repr__(self):
        return f"DatasetFolder({str(self.path)!r})"

    # layout
    @property
    def meta_path(self) -> Path:
        return self.path / "dataset.json"

    @property
    def index_path(self) -> Path:
        return self.path / INDEX_NAME

    @property
    def checksums_path(self) -> Path:
        return self.path / CHECKSUMS

    def shard_path(self, shard: str) -> Path:
        """Path of a shard, by its name with or without ``.h5``."""
        return self.path / "shards" / (shard if shard.endswith(".h5") else f"{shard}.h5")

    def mesh_path(self, object_name: str) -> Path:
        return self.path / "meshes" / f"{object_name}.npz"

    def grasps_path(self, object_name: str) -> Path:
        return self.path / "grasps" / f"{object_name}.h5"

    # reading
    def meta(self) -> dict:
        """``dataset.json`` as written (format tag and configuration)."""
        if not self.meta_path.exists():
            raise FileNotFoundError(f"{self.meta_path}: not a ymlab dataset folder")
        try:
            return json.loads(self.meta_path.read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(f"{self.meta_path}: not valid JSON ({exc})") from exc

    def config(self):
        """The :class:`ymlab.configs.DatasetConfig` the dataset was made with."""
        return DatasetConfig.from_json(json.dumps(self.meta()["config"]))

    def index(self):
        """The index table (pandas) of a finished dataset, refused (ValueError) when its bytes differ from the
        SHA-256 recorded when it was written: its labels would be trusted without being the shards'."""
        import pandas as pd

        if not self.path.is_dir():
            raise FileNotFoundError(f"{self.path}: no such dataset folder")
        if not self.index_path.exists():
            raise FileNotFoundError(f"{self.index_path}: no index; the dataset is unfinished (rerun generate to resume)")
        recorded = self.recorded_checksums(INDEX_NAME)
        if recorded is not None:
            actual = file_sha256(self.index_path)
            if actual != recorded:
                raise ValueError(f"{self.index_path}: edited after it was written (SHA-256 {actual[:12]}… differs from {recorded[:12]}… "
                                 "recorded with it); rerun generate on the folder, which rebuilds the index from the shards")
        return pd.read_csv(self.index_path)

    def check_index(self, index=None) -> int:
        """Compare every row of the index with its shard's own values (:data:`INDEX_SHARD_COLUMNS`, to the bit as
        written) and raise ValueError naming the first row and column that differ; returns the rows checked. A
        check that needs no recorded checksum, for folders whose index was written before it had one."""
        index = self.index() if index is None else index
        for shard, rows in index.groupby("shard", sort=True):
            scalars = self.shard_scalars(shard)
            at = rows["row"].to_numpy(int)
            if at.size and (at.min() < 0 or at.max() >= len(scalars["sample"])):
                raise ValueError(f"{self.index_path}: rows of {shard} point past its {len(scalars['sample'])} samples")
            for col in INDEX_SHARD_COLUMNS:
                if col not in rows:
                    raise ValueError(f"{self.index_path}: has no column {col!r}")
                mine = rows[col].to_numpy(float)
                theirs = np.asarray(scalars[col], float)[at]
                bad = np.flatnonzero(~((mine == theirs) | (np.isnan(mine) & np.isnan(theirs))))
                if bad.size:
                    r = rows.iloc[bad[0]]
                    raise ValueError(f"{self.index_path}: sample {int(r['sample'])}'s {col} is {mine[bad[0]]!r} but its shard {shard} "
                                     f"holds {theirs[bad[0]]!r} ({bad.size} row(s) of that shard differ); the index was edited: rerun "
                                     "generate on the folder, which rebuilds it from the shards")
        return len(index)

    def mesh(self, object_name: str):
        from .meshes import TetMesh  # here, not above: reading a dataset for training loads no mesher

        return TetMesh.load(self.mesh_path(object_name))

    def grasps(self, object_name: str):
        from .grasps import load_grasps  # (the grasp sampler imports the meshers)

        return load_grasps(self.grasps_path(object_name))

    def open_shard(self, shard: str):
        """The shard as an open, read-only ``h5py.File``; an unreadable file is named in the error."""
        import h5py

        path = self.shard_path(shard)
        with self.naming_errors(shard):
            return h5py.File(path, "r")

    @contextlib.contextmanager
    def naming_errors(self, shard: str):
        """Turn a read error inside the block (HDF5's ``OSError: filter returned failure`` of a damaged chunk,
        a missing dataset) into a ValueError that names the shard."""
        try:
            yield
        except (OSError, KeyError) as exc:
            raise ValueError(f"{self.shard_path(shard)}: corrupt or truncated shard ({type(exc).__name__}: {exc}); "
                             "move it away and rerun generate to regenerate it") from exc

    # checksums
    def recorded_checksums(self, name: str | None = None):
        """Shard file name -> SHA-256 recorded when it was written (the last entry of a name wins; a partial
        last line of an interrupted append is ignored); with ``name`` (e.g. ``"index.csv"``) that file's recorded
        digest, or None."""
        shards, others = {}, {}
        if self.checksums_path.exists():
            for line in self.checksums_path.read_text().splitlines():
                digest, _, entry = line.partition("  ")
                if len(digest) != 64:
                    continue
                if entry.startswith("shards/"):
                    shards[entry[len("shards/"):]] = digest
                elif entry:
                    others[entry] = digest
        return shards if name is None else others.get(name)

    def check_shard_arrays(self, shard: str) -> bool:
        """Raise ValueError naming the shard if its arrays differ from the ``arrays_sha256`` it recorded of itself
        when it was written; False for a shard made before shards recorded it."""
        with self.open_shard(shard) as f, self.naming_errors(shard):
            own = f.attrs.get("arrays_sha256")
            if own is None:
                return False
            actual = arrays_sha256({k: f[k][()] for k in f.keys()})
        if actual != str(own):
            raise ValueError(f"{self.shard_path(shard)}: damaged shard (its arrays' SHA-256 {actual[:12]}… differs from the "
                             f"{str(own)[:12]}… it recorded when it was written); move it away and rerun generate")
        return True

    def record_checksum(self, shard: str, digest: str | None = None) -> str:
        """Append the shard's SHA-256 (computed unless given) to ``checksums.sha256``; returns it."""
        digest = digest or file_sha256(self.shard_path(shard))
        self._append_checksum(digest, f"shards/{self.shard_path(shard).name}")
        return digest

    def _append_checksum(self, digest: str, entry: str) -> None:
        """One ``sha256sum`` line for ``entry`` (a path inside the folder), appended and synced to disk."""
        with open(self.checksums_path, "a") as f:
            f.write(f"{digest}  {entry}\n")
            f.flush()
            os.fsync(f.fileno())

    def check_checksum(self, shard: str, recorded: dict | None = None) -> bool:
        """Raise ValueError naming the shard if its bytes differ from the checksum recorded for it; False when
        none is recorded (a shard written before checksums were kept, or by a worker whose parent died)."""
        recorded = self.recorded_checksums() if recorded is None else recorded
        name = self.shard_path(shard).name
        if name not in recorded:
            return False
        actual = file_sha256(self.shard_path(shard))
        if actual != recorded[name]:
            raise ValueError(f"{self.shard_path(shard)}: damaged shard (SHA-256 {actual[:12]}… differs from "
                             f"{recorded[name][:12]}… recorded when it was written); move it away and rerun generate")
        return True

    def verify(self, shards=None) -> int:
        """Check the index against its recorded checksum and every row of it against its shard's values
        (:meth:`check_index`), ``dataset.json`` against the configuration hash each shard records, and every shard of the index (or ``shards``) against its recorded checksum, or,
        where none is recorded, against the arrays' digest it holds; raise ValueError naming the first damaged
        or missing one. Returns how many shards were checked against a recorded checksum (0: none recorded)."""
        recorded = self.recorded_checksums()
        index = self.index()
        made_with = config_hash(self.config())
        shards = sorted(index["shard"].unique()) if shards is None else shards
        checked = 0
        for shard in shards:
            if not self.shard_path(shard).exists():
                raise FileNotFoundError(f"{self.shard_path(shard)}: shard listed in the index is missing")
            own = self.shard_attrs(shard).get("config_hash")
            if own is not None and str(own) != made_with:
                raise ValueError(f"{self.meta_path}: its configuration (hash {made_with}) is not the one {shard} was made with ({own}); "
                                 "was dataset.json edited, or the shard copied from another dataset?")
            ok = self.check_checksum(shard, recorded)
            checked += ok
            if not ok:
                self.check_shard_arrays(shard)
        self.check_index(index)
        return checked

    # lock
    @contextlib.contextmanager
    def lock(self):
        """Hold ``.lock`` for the block (an ``fcntl`` lock, which the kernel drops when its process dies, so a
        killed run never leaves a lock behind; the file holds the holder's PID and host for the message).
        Raises :class:`FolderLocked` while another process holds it."""
        import fcntl

        if self.path.exists() and not self.path.is_dir():
            raise ValueError(f"{self.path}: is a file, not a dataset folder")
        self.path.mkdir(parents=True, exist_ok=True)
        path = self.path / LOCK
        while True:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 200, 0).decode(errors="replace").split()
                os.close(fd)
                who = f"PID {holder[0]} on {holder[1]}" if len(holder) > 1 else "another process"
                raise FolderLocked(f"{self.path}: another run ({who}) is writing this dataset; wait for it to finish") from None
            try:  # the file may have been removed by a holder that just finished: then lock the new one
                same = os.fstat(fd).st_ino == os.stat(path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()} {socket.gethostname()}".encode(), 0)
            yield
        finally:
            path.unlink(missing_ok=True)  # while still holding it: a waiting opener sees the inode change and retries
            os.close(fd)

    def shard_attrs(self, shard: str) -> dict:
        with self.open_shard(shard) as f, self.naming_errors(shard):
            return dict(f.attrs)

    def shard_arrays(self, shard: str) -> dict:
        """Every array of a shard, read whole (depth images as stored: uint16)."""
        with self.open_shard(shard) as f, self.naming_errors(shard):
            return {k: f[k][()] for k in f.keys()}

    def shard_scalars(self, shard: str) -> dict:
        """The per-sample scalars (:data:`SCALARS`) of a shard."""
        with self.open_shard(shard) as f, self.naming_errors(shard):
            return {k: f[k][()] for k in SCALARS}

    def depth_m(self, shard: str, rows=None, resolution_m: float | None = None) -> dict:
        """The depth images (m, float32) of a shard's ``rows`` (default: all): ``{"depth_initial": (k, H, W), ...}``."""
        res = self.config().depth_resolution_m if resolution_m is None else resolution_m
        with self.open_shard(shard) as f, self.naming_errors(shard):
            out = {}
            for key in DEPTH_KEYS:
                # one image per chunk: read only the rows asked for, not the whole shard
                stored = f[key][()] if rows is None else np.stack([f[key][int(r)] for r in np.asarray(rows)])
                out[key] = stored.astype(np.float32) * np.float32(res)
        return out

    def depth_pair_m(self, sample: int, index=None) -> tuple[np.ndarray, np.ndarray]:
        """Sample ``sample``'s initial and final depth images (m)."""
        index = self.index() if index is None else index
        row = index.set_index("sample").loc[int(sample)]
        d = self.depth_m(row["shard"], [int(row["row"])])
        return d["depth_initial"][0], d["depth_final"][0]

    # writing
    def write_meta(self, config) -> None:
        with atomic_path(self.meta_path) as tmp:
            tmp.write_text(json.dumps({"format": FORMAT, "config": json.loads(config.to_json())}, indent=2))

    def write_index(self, index) -> None:
        """Write ``index.csv`` atomically and record its SHA-256 in ``checksums.sha256``."""
        with atomic_path(self.index_path) as tmp:
            index.to_csv(tmp, index=False, float_format="%.17g")
            digest = file_sha256(tmp)
        self._append_checksum(digest, INDEX_NAME)

    def write_shard(self, shard: str, attrs: dict, scalars: dict, force_per_pad_n, depth_initial, depth_final, traces=None) -> Path:
        """Write a complete shard atomically: ``scalars`` (:data:`SCALARS`), the pads' forces (k, 2) in N, the
        depth images (k, H, W) as uint16, optional traces (k, T, 3) as float32; ``attrs`` plus ``complete``. Refused
        (:class:`DiskFull`, one line) where the disk lacks the arrays' uncompressed size, or fills while writing."""
        path = self.shard_path(shard)
        arrays = {k: np.asarray(scalars[k], np.int64 if k == "sample" else np.float64) for k in SCALARS}
        arrays["force_per_pad_n"] = np.asarray(force_per_pad_n)
        arrays.update(zip(DEPTH_KEYS, (np.asarray(depth_initial), np.asarray(depth_final))))
        if traces is not None and len(traces):
            arrays["traces"] = np.asarray(traces, np.float32)
        # its arrays uncompressed bound it from above: refused here, in one line, rather than by HDF5 half-way through
        check_free_space(path.parent, sum(a.nbytes for a in arrays.values()) + 65536, f"shard {path.name}")
        try:
            self._write_shard_file(path, attrs, arrays)
        except OSError as exc:
            import errno

            if exc.errno == errno.ENOSPC or "No space left" in str(exc):
                raise DiskFull(f"{path.parent}: the disk filled while writing {path.name} ({' '.join(str(exc).split())}); "
                               "free some space and run again") from None
            raise
        return path

    def _write_shard_file(self, path: Path, attrs: dict, arrays: dict) -> None:
        import h5py

        with atomic_path(path) as tmp:
            with h5py.File(tmp, "w") as f:
                f.attrs["format"] = SHARD_FORMAT
                for k, v in attrs.items():
                    f.attrs[k] = v
                for k, a in arrays.items():
                    if k in DEPTH_KEYS or k == "traces":
                        f.create_dataset(k, data=a, chunks=(1, *a.shape[1:]) if k in DEPTH_KEYS else None, compression="gzip",
                                         compression_opts=4, shuffle=True)
                    else:
                        f.create_dataset(k, data=a)
                f.attrs["arrays_sha256"] = arrays_sha256(arrays)
                f.attrs["complete"] = True

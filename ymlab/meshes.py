"""Tetrahedral meshes: fTetWild (PyPI ``wildmeshing``, seeded so that it repeats itself) with an on-disk cache, gmsh (an independent mesher,
deterministic), structured box meshes, quality.

Coordinates are in metres. Tetrahedra are stored positively oriented (det[x1-x0, x2-x0, x3-x0] > 0).
"""
from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import math
import os
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import trimesh

from .configs import MESHERS
from .files import CACHE_ROOT, cached
from .objects import is_object_name, load_surface, make_object
from .threads import die_with_parent

#: fTetWild's target edge length as a fraction of the bounding-box diagonal used for every dataset.
#: Chosen by the convergence study of the meshes chapter (a ~5k-tet lemon).
DEFAULT_EDGE_LENGTH_R = 0.1

#: Where fTetWild results are cached unless told otherwise (under ``$YMLAB_CACHE``; see :mod:`ymlab.store`).
DEFAULT_CACHE = CACHE_ROOT / "tetmesh"


class _NodalMesh:
    """What linear and ten-node tetrahedral meshes share: counts, surface nodes and the surface as a trimesh."""

    @property
    def n_nodes(self) -> int:
        return len(self.nodes)

    @property
    def n_tets(self) -> int:
        return len(self.tets)

    @cached_property
    def surface_nodes(self) -> np.ndarray:
        """Indices of the nodes on the boundary."""
        return np.unique(self.surface_faces)

    def surface(self, displacement: np.ndarray | None = None) -> trimesh.Trimesh:
        """The boundary (:attr:`surface_faces`) as a trimesh, optionally displaced by a nodal field (N, 3) in m."""
        x = self.nodes if displacement is None else self.nodes + displacement
        return trimesh.Trimesh(x, self.surface_faces, process=False)


@dataclass(frozen=True)
class TetMesh(_NodalMesh):
    """A tetrahedral mesh: ``nodes`` (N, 3) in m and ``tets`` (M, 4) node indices, positively oriented."""

    nodes: np.ndarray
    tets: np.ndarray

    def __post_init__(self):
        nodes = np.ascontiguousarray(self.nodes, dtype=float)
        tets = np.ascontiguousarray(self.tets, dtype=np.int64)
        if nodes.ndim != 2 or nodes.shape[1] != 3 or tets.ndim != 2 or tets.shape[1] != 4 or len(tets) == 0:
            raise ValueError(f"a TetMesh needs nodes (N, 3) and tets (M, 4); got {nodes.shape} and {tets.shape}")
        if tets.min() < 0 or tets.max() >= len(nodes):
            raise ValueError("tet indices out of range")
        vol = _signed_volumes(nodes, tets)
        tets = np.where((vol < 0)[:, None], tets[:, [0, 2, 1, 3]], tets)
        object.__setattr__(self, "nodes", nodes)
        object.__setattr__(self, "tets", tets)

    @cached_property
    def volumes(self) -> np.ndarray:
        """Volume of each tetrahedron (m³)."""
        return _signed_volumes(self.nodes, self.tets)

    @cached_property
    def surface_faces(self) -> np.ndarray:
        """Boundary triangles (K, 3), oriented with outward normals."""
        local = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]])
        faces = self.tets[:, local].reshape(-1, 3)
        key = np.sort(faces, axis=1)
        _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
        return faces[counts[inverse.ravel()] == 1]

    def min_dihedral_deg(self) -> np.ndarray:
        """Smallest of the six dihedral angles of each tetrahedron (degrees)."""
        return np.degrees(_dihedral_angles(self.nodes[self.tets]).min(axis=1))

    def flat_tets(self, rel_volume: float = 1e-9) -> np.ndarray:
        """Indices of the tetrahedra flat to round-off: volume at most ``rel_volume`` × the median tetrahedron's. A flat
        tetrahedron's stiffness grows as its faces' area² / its volume, so one of them makes the assembled matrix
        numerically indefinite (a Cholesky factorisation fails) although every other element is sound."""
        if not (np.isfinite(rel_volume) and 0 < rel_volume < 1):
            raise ValueError(f"rel_volume must lie in (0, 1), got {rel_volume}")
        return np.flatnonzero(self.volumes <= rel_volume * np.median(self.volumes))

    def without_flat_tets(self, rel_volume: float = 1e-9) -> "TetMesh":
        """The mesh less its :meth:`flat_tets` (and any node left in none). A flat tetrahedron has no volume: without
        it, the faces it shared become boundary faces, a slit whose two sides are tied at its four nodes (they part
        only where the displacement is not linear across it), where with it the stiffness matrix is numerically
        indefinite or stiffened. A node of the slit can become a surface node (contact looks for candidates among
        those; far from the pads, as in the case of studies/grasp_from_depth that was looked at, it changes nothing)."""
        flat = self.flat_tets(rel_volume)
        if len(flat) == len(self.tets):
            raise ValueError("every tetrahedron of this mesh is flat")
        return _compact(self.nodes, np.delete(self.tets, flat, axis=0)) if len(flat) else self

    def quality(self) -> dict:
        """Summary numbers: counts, volume (m³), dihedral angles (deg), edge lengths (m)."""
        dih = self.min_dihedral_deg()
        e = self.nodes[self.tets[:, [0, 0, 0, 1, 1, 2]]] - self.nodes[self.tets[:, [1, 2, 3, 2, 3, 3]]]
        edges = np.linalg.norm(e, axis=-1)
        return {
            "n_nodes": self.n_nodes,
            "n_tets": self.n_tets,
            "volume_m3": float(self.volumes.sum()),
            "min_dihedral_deg": float(dih.min()),
            "p01_dihedral_deg": float(np.percentile(dih, 1)),
            "mean_edge_m": float(edges.mean()),
        }

    #: Polynomial degree of the displacement on each tetrahedron (linear; :class:`QuadraticTetMesh` has 2).
    order = 1

    def quadratic(self) -> "QuadraticTetMesh":
        """The same tetrahedra with ten nodes each (:class:`QuadraticTetMesh`)."""
        return QuadraticTetMesh(self)

    def save(self, path: str | Path) -> None:
        np.savez_compressed(path, nodes=self.nodes, tets=self.tets)

    @classmethod
    def load(cls, path: str | Path) -> "TetMesh":
        try:
            with np.load(path) as f:
                return cls(f["nodes"], f["tets"])
        except Exception as exc:
            raise ValueError(f"{path}: not a ymlab tetrahedral mesh ({exc})") from exc


#: The corner pairs of a ten-node tetrahedron's edge nodes 4-9, in order.
TET10_EDGES = np.array([(0, 1), (1, 2), (0, 2), (0, 3), (1, 3), (2, 3)])


class QuadraticTetMesh(_NodalMesh):
    """Ten-node (quadratic) tetrahedra on the straight-sided tetrahedra of ``linear`` (a :class:`TetMesh`).

    ``nodes`` (N + E, 3) in m are the corner mesh's N nodes, then one at the midpoint of each of its E edges;
    ``tets`` (M, 10) the four corners, then the edge nodes of :data:`TET10_EDGES`. The geometry is the corner
    mesh's (flat faces): only the displacement is quadratic, u = Σ_a N_a u_a with N_i = L_i (2 L_i − 1) at a corner
    and N_ij = 4 L_i L_j at an edge (L: barycentric coordinates). ``surface_faces`` splits every boundary triangle
    into four flat ones through its edge nodes (for drawing and for finding surface nodes)."""

    order = 2

    def __init__(self, linear: TetMesh):
        if not isinstance(linear, TetMesh):
            raise TypeError("a QuadraticTetMesh is made from a ymlab TetMesh (linear tetrahedra)")
        self.linear = linear
        pairs = np.sort(linear.tets[:, TET10_EDGES].reshape(-1, 2), axis=1)
        self.edges, inverse = np.unique(pairs, axis=0, return_inverse=True)
        n = linear.n_nodes
        self.nodes = np.vstack([linear.nodes, linear.nodes[self.edges].mean(axis=1)])
        self.tets = np.hstack([linear.tets, n + inverse.reshape(-1, 6)])
        for a in (self.nodes, self.tets, self.edges):
            a.setflags(write=False)

    @property
    def volumes(self) -> np.ndarray:
        """Volume of each tetrahedron (m³)."""
        return self.linear.volumes

    @cached_property
    def _edge_keys(self) -> np.ndarray:
        """a · N + b of each edge (a < b), ascending as :attr:`edges` is sorted."""
        return self.edges[:, 0] * self.linear.n_nodes + self.edges[:, 1]

    def edge_nodes(self, a, b) -> np.ndarray:
        """The edge node between corner nodes ``a`` and ``b`` (arrays of the same shape)."""
        key = np.sort(np.stack([np.asarray(a), np.asarray(b)], axis=-1), axis=-1)
        at = np.searchsorted(self._edge_keys, key[..., 0] * self.linear.n_nodes + key[..., 1])
        return self.linear.n_nodes + at

    @cached_property
    def surface_faces(self) -> np.ndarray:
        """Boundary triangles (4K, 3), outward: each of the corner mesh's K split in four at its edge nodes."""
        f = self.linear.surface_faces
        m01, m12, m20 = (self.edge_nodes(f[:, i], f[:, j]) for i, j in ((0, 1), (1, 2), (2, 0)))
        return np.vstack([np.c_[f[:, 0], m01, m20], np.c_[m01, f[:, 1], m12], np.c_[m20, m12, f[:, 2]], np.c_[m01, m12, m20]])

    def quality(self) -> dict:
        """The corner mesh's :meth:`TetMesh.quality`, with the node count of the quadratic mesh and its order."""
        return {**self.linear.quality(), "n_nodes": self.n_nodes, "order": 2}


def _signed_volumes(nodes: np.ndarray, tets: np.ndarray) -> np.ndarray:
    x = nodes[tets]
    return np.linalg.det(x[:, 1:] - x[:, :1]) / 6.0


def _dihedral_angles(x: np.ndarray) -> np.ndarray:
    """Six dihedral angles (rad) of tetrahedra with vertices x (M, 4, 3)."""
    faces = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]])
    a, b, c = (x[:, faces[:, k]] for k in range(3))
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    pairs = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]
    cos = np.stack([-(n[:, i] * n[:, j]).sum(-1) for i, j in pairs], axis=1)
    return np.arccos(np.clip(cos, -1, 1))


def box_tet_mesh(extents_m, divisions) -> TetMesh:
    """Structured mesh of a box centred at the origin: each of nx·ny·nz hexahedra split into 6 tetrahedra."""
    ex = np.asarray(extents_m, float)
    n = np.asarray(divisions, int)
    if ex.shape != (3,) or n.shape != (3,) or (ex <= 0).any() or (n < 1).any():
        raise ValueError("box_tet_mesh needs three positive extents and three positive division counts")
    axes = [np.linspace(-e / 2, e / 2, k + 1) for e, k in zip(ex, n)]
    nodes = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    idx = np.arange(len(nodes)).reshape(n + 1)
    i, j, k = (g.ravel() for g in np.meshgrid(*[np.arange(m) for m in n], indexing="ij"))
    corner = np.stack(
        [idx[i + a, j + b, k + c] for a, b, c in [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)]],
        1,
    )
    # Kuhn split along the 0-6 diagonal: conforming across neighbouring hexahedra.
    split = np.array([[0, 1, 2, 6], [0, 2, 3, 6], [0, 3, 7, 6], [0, 7, 4, 6], [0, 4, 5, 6], [0, 5, 1, 6]])
    return TetMesh(nodes, corner[:, split].reshape(-1, 4))


@contextlib.contextmanager
def _quiet_stdout():
    """Silence C-level stdout (fTetWild prints its log there)."""
    try:
        fd = os.dup(1)
    except OSError:
        yield
        return
    with open(os.devnull, "w") as devnull:
        os.dup2(devnull.fileno(), 1)
        try:
            yield
        finally:
            os.dup2(fd, 1)
            os.close(fd)


@contextlib.contextmanager
def _in_temporary_directory():
    import tempfile

    cwd = os.getcwd()
    with tempfile.TemporaryDirectory(prefix="ymlab-ftetwild-") as tmp:
        os.chdir(tmp)
        try:
            yield
        finally:
            os.chdir(cwd)


def surface_hash(surface: trimesh.Trimesh, **params) -> str:
    """SHA-256 of a surface's vertices, faces and meshing parameters (the cache key)."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(surface.vertices, float).tobytes())
    h.update(np.ascontiguousarray(surface.faces, np.int64).tobytes())
    h.update(repr(sorted(params.items())).encode())
    return h.hexdigest()[:24]


def tetrahedralize(
    surface: trimesh.Trimesh,
    edge_length_r: float = DEFAULT_EDGE_LENGTH_R,
    epsilon: float = 1e-3,
    stop_quality: float = 10.0,
    cache_dir: str | Path | None = DEFAULT_CACHE,
) -> TetMesh:
    """Tetrahedralise a closed surface with fTetWild.

    ``edge_length_r`` is the target edge length relative to the bounding-box diagonal and ``epsilon`` the
    allowed surface deviation, also relative. fTetWild shuffles the input triangles with a seed from
    ``std::random_device``, so its output varies from run to run; ymlab fixes that seed
    (:func:`seeded_random_device_library`) and the same surface gives the same mesh on every machine. Where no C
    compiler can build that library, a warning says so and the meshes vary again. The result is cached under
    ``cache_dir`` keyed by :func:`surface_hash` (seeded and unseeded meshes apart); ``cache_dir=None`` always remeshes.
    """
    if not surface.is_watertight:
        raise ValueError("tetrahedralize needs a closed (watertight) surface")
    if not 0 < edge_length_r < 1 or not 0 < epsilon < 0.1:
        raise ValueError("edge_length_r must be in (0, 1) and epsilon in (0, 0.1)")
    key = ftetwild_cache_key(surface, edge_length_r, epsilon, stop_quality)

    def make():
        if len(surface.faces) > MAX_FTETWILD_FACES:  # refused at once, before minutes of silence
            raise ValueError(f"a surface of {len(surface.faces):,} triangles: fTetWild would take minutes on it, and its time limit "
                             f"(a retry with another seed) would make the mesh depend on the machine's load; simplify it below "
                             f"{MAX_FTETWILD_FACES:,} triangles first (e.g. trimesh's simplify_quadric_decimation, or MeshLab's "
                             "quadric edge collapse): the FEM's elements are millimetres, far coarser than such a surface")
        return _ftetwild(surface, edge_length_r, epsilon, stop_quality)

    return cached(cache_dir, key, make, TetMesh.load, lambda mesh, path: mesh.save(path))


#: the most triangles :func:`tetrahedralize` takes: the thesis's objects have 12-5,120, and a surface of 328,000 ran
#: past fTetWild's 180 s limit on this 2-core machine
MAX_FTETWILD_FACES = 100_000


def ftetwild_cache_key(surface: trimesh.Trimesh, edge_length_r: float = DEFAULT_EDGE_LENGTH_R, epsilon: float = 1e-3,
                       stop_quality: float = 10.0) -> str:
    """The cache key of :func:`tetrahedralize`'s mesh: :func:`surface_hash` of the surface, the parameters and, where
    fTetWild is seeded, the seed."""
    seeded = {"face_order_seed": FTETWILD_SEED} if seeded_random_device_library() is not None else {}
    return surface_hash(surface, edge_length_r=edge_length_r, epsilon=epsilon, stop_quality=stop_quality, **seeded)


#: The seed fTetWild's triangle shuffle gets on a first attempt (attempt k gets ``FTETWILD_SEED + k − 1``).
FTETWILD_SEED = 5489

_RANDOM_DEVICE_SOURCE = """\
/* ymlab: std::random_device::operator() returns $YMLAB_RANDOM_DEVICE_SEED (default 5489) instead of entropy.
   Preloaded into fTetWild's child process only, whose triangle shuffle is seeded from a random_device. */
#include <stdlib.h>
unsigned int _ZNSt13random_device9_M_getvalEv(void *self) {
    const char *s = getenv("YMLAB_RANDOM_DEVICE_SEED");
    (void)self;
    return s ? (unsigned int)strtoul(s, NULL, 10) : 5489u;
}
"""
_random_device_library: list = []  # [path or None], once per process


def seeded_random_device_library() -> Path | None:
    """A shared library that replaces ``std::random_device``'s draw by ``$YMLAB_RANDOM_DEVICE_SEED``, built once
    with the C compiler (``$CC``, ``cc`` or ``gcc``) under the cache root; None, with a warning, where none builds.

    fTetWild (``TriangleInsertion.cpp``) seeds the shuffle of the triangles it inserts from a
    ``std::random_device``; with this library preloaded (``LD_PRELOAD``) in its child process the shuffle, and so
    the mesh, is the same on every run of the same ``wildmeshing`` build (unless a retry needed another seed)."""
    if _random_device_library:
        return _random_device_library[0]
    import platform
    import re
    import shlex
    import shutil
    import subprocess
    import sys
    import tempfile
    import warnings

    path, why = None, ""
    cc = os.environ.get("CC")
    compiler = shlex.split(cc) if cc else [c for c in (shutil.which("cc") or shutil.which("gcc"),) if c]
    digest = hashlib.sha256((_RANDOM_DEVICE_SOURCE + platform.machine()).encode()).hexdigest()[:12]
    target = CACHE_ROOT / "lib" / f"ymlab_random_device_{digest}.so"
    if not sys.platform.startswith("linux"):
        why = "it needs Linux"
    elif re.search(r"[\s:]", str(target)):
        why = f"its path {target} holds a space or a colon, which LD_PRELOAD cannot take; point YMLAB_CACHE elsewhere"
    elif target.exists():
        path = target
    elif not compiler:
        why = "no C compiler ($CC, cc or gcc)"
    else:
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(prefix=".ymlab-cc-", dir=target.parent) as tmp:  # same filesystem: replace is atomic
                src, lib = Path(tmp) / "rd.c", Path(tmp) / "rd.so"
                src.write_text(_RANDOM_DEVICE_SOURCE)
                out = subprocess.run([*compiler, "-O2", "-shared", "-fPIC", "-o", str(lib), str(src)], capture_output=True, text=True, timeout=120)
                if out.returncode == 0:
                    os.replace(lib, target)
                    path = target
                else:
                    why = f"{' '.join(compiler)} failed: {out.stderr.strip()[-300:]}"
        except (OSError, subprocess.SubprocessError) as exc:
            why = f"building it in {target.parent} failed: {exc}"
    if path is None:
        warnings.warn(f"fTetWild's meshes will vary from run to run: ymlab could not build the library that seeds it ({why})",
                      RuntimeWarning, stacklevel=2)
    _random_device_library.append(path)
    return path


#: fTetWild's wall-clock limit per attempt (s; ``$YMLAB_FTETWILD_TIMEOUT_S`` overrides) and the attempts made.
#: A meshing of a dataset object takes 2–10 s here, but now and then one runs for tens of minutes in fTetWild's
#: edge swapping, so a run past the limit is stopped and redone with another seed of the triangle shuffle.
FTETWILD_TIMEOUT_S = 180.0
FTETWILD_ATTEMPTS = 3


def _ftetwild_timeout_s() -> float:
    raw = os.environ.get("YMLAB_FTETWILD_TIMEOUT_S")
    if raw is None:
        return FTETWILD_TIMEOUT_S
    try:
        value = float(raw)
    except ValueError:
        value = float("nan")
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"YMLAB_FTETWILD_TIMEOUT_S must be a positive number of seconds, got {raw!r}")
    return value


def _ftetwild(surface: trimesh.Trimesh, edge_length_r: float, epsilon: float, stop_quality: float,
              timeout_s: float | None = None, attempts: int = FTETWILD_ATTEMPTS) -> TetMesh:
    """fTetWild in a child process, stopped after ``timeout_s`` (default :data:`FTETWILD_TIMEOUT_S`) or killed by
    a signal (a crash), and started again, at most ``attempts`` times; a child that exits with an error names
    fTetWild's last words. The child dies with this process, and is killed if this one is interrupted."""
    import site
    import subprocess
    import sys
    import tempfile
    import warnings

    timeout_s = _ftetwild_timeout_s() if timeout_s is None else float(timeout_s)
    if not (np.isfinite(timeout_s) and timeout_s > 0) or isinstance(attempts, bool) or not isinstance(attempts, int) or attempts < 1:
        raise ValueError(f"fTetWild needs a positive time limit and at least one attempt, got {timeout_s} s and {attempts!r}")
    package_root = str(Path(__file__).resolve().parents[1])
    env = dict(os.environ)
    library = seeded_random_device_library()
    if library is not None:
        env["LD_PRELOAD"] = os.pathsep.join(p for p in (str(library), os.environ.get("LD_PRELOAD", "")) if p)
        env["YMLAB_RANDOM_DEVICE_LIBRARY"] = str(library)  # the child checks that it was loaded
    if package_root not in site.getsitepackages():  # a checkout, not an installed package: make it importable
        env["PYTHONPATH"] = os.pathsep.join(p for p in (package_root, os.environ.get("PYTHONPATH", "")) if p)
    command = [sys.executable, *subprocess._args_from_interpreter_flags(), "-c",
               "import sys; from ymlab.meshes import _ftetwild_child; _ftetwild_child(sys.argv[1], int(sys.argv[2]))"]
    why = "ran past its time limit"
    with tempfile.TemporaryDirectory(prefix="ymlab-ftetwild-") as tmp:
        np.savez(Path(tmp) / "surface.npz", vertices=np.asarray(surface.vertices, float), faces=np.asarray(surface.faces, np.int32),
                 params=np.array([edge_length_r, epsilon, stop_quality]))
        for attempt in range(1, attempts + 1):
            env["YMLAB_RANDOM_DEVICE_SEED"] = str(FTETWILD_SEED + attempt - 1)  # a run that hangs is not repeated as it was
            child = subprocess.Popen([*command, tmp, str(os.getpid())], cwd=tmp, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
            try:
                _, err = child.communicate(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                child.kill()
                child.communicate()
                why = f"ran past {timeout_s:g} s"
            except BaseException:  # an interrupt: never leave a meshing running
                child.kill()
                child.wait()
                raise
            else:
                if child.returncode == 0:
                    if attempt > 1 and library is not None:
                        warnings.warn(f"fTetWild's mesh comes from attempt {attempt}, seed {env['YMLAB_RANDOM_DEVICE_SEED']}: a machine "
                                      f"that finished attempt 1 within the limit has seed {FTETWILD_SEED}'s mesh instead", RuntimeWarning, stacklevel=3)
                    with np.load(Path(tmp) / "tets.npz") as out:
                        return _compact(out["nodes"], out["tets"])
                if child.returncode > 0:
                    last = err.decode(errors="replace").strip().splitlines()[-3:]
                    raise RuntimeError(f"fTetWild failed (exit {child.returncode}): {' | '.join(last)}")
                why = f"was killed by signal {-child.returncode}"
            warnings.warn(f"fTetWild {why} (attempt {attempt} of {attempts}); {'starting it again' if attempt < attempts else 'giving up'}",
                          RuntimeWarning, stacklevel=3)
    raise RuntimeError(f"fTetWild {why} in each of {attempts} attempts; raise YMLAB_FTETWILD_TIMEOUT_S or mesh with gmsh")


def _ftetwild_child(folder: str, parent_pid: int) -> None:
    """The child's side of :func:`_ftetwild`: ``surface.npz`` in ``folder`` → ``tets.npz``; it dies with
    ``parent_pid`` (set here, after exec: nothing runs between fork and exec)."""
    die_with_parent(parent_pid)
    library = os.environ.get("YMLAB_RANDOM_DEVICE_LIBRARY")
    if library and library not in Path("/proc/self/maps").read_text():  # ld.so ignores a preload it cannot load
        raise SystemExit(f"the library that seeds fTetWild, {library}, was not loaded (LD_PRELOAD); remove it to have it rebuilt")
    import wildmeshing

    folder = Path(folder)
    with np.load(folder / "surface.npz") as inp:
        vertices, faces, (edge_length_r, epsilon, stop_quality) = inp["vertices"], inp["faces"], inp["params"]
    with _quiet_stdout(), _in_temporary_directory():  # fTetWild drops a __tracked_surface.stl in the cwd
        tz = wildmeshing.Tetrahedralizer(stop_quality=float(stop_quality), edge_length_r=float(edge_length_r), epsilon=float(epsilon),
                                         max_threads=1)  # one thread: no order of parallel work to vary between machines
        tz.set_log_level(6)
        tz.set_mesh(vertices, faces)
        tz.tetrahedralize()
        nodes, tets = tz.get_tet_mesh()[:2]
    np.savez(folder / "tets.npz.tmp.npz", nodes=np.asarray(nodes, float), tets=np.asarray(tets, np.int64))
    os.replace(folder / "tets.npz.tmp.npz", folder / "tets.npz")


def _compact(nodes: np.ndarray, tets: np.ndarray) -> TetMesh:
    """A TetMesh of the nodes that some tetrahedron uses, renumbered."""
    used = np.unique(tets)
    remap = np.full(len(nodes), -1)
    remap[used] = np.arange(len(used))
    return TetMesh(nodes[used], remap[tets])


@dataclass(frozen=True)
class SizeField:
    """A mesh size (m) graded away from points (e.g. a grasp's contacts): ``size_near_m`` within ``near_m`` of
    the nearest point, growing by ``grade`` metres of size per metre of distance beyond, capped at ``size_far_m``.

    h(x) = min(size_far, size_near + grade · max(0, d(x) − near)), d the distance to the nearest point. With no
    points the size is ``size_far_m`` everywhere. ``scaled(s)`` is the field s · h(x) (both sizes and the grade
    times s): one level of a refinement sequence that refines everywhere by the same factor."""

    size_far_m: float
    points_m: tuple = ()
    size_near_m: float | None = None
    near_m: float = 0.0
    grade: float = 0.3

    def __post_init__(self):
        near = self.size_far_m if self.size_near_m is None else self.size_near_m
        if not (np.isfinite(self.size_far_m) and 0 < near <= self.size_far_m and self.near_m >= 0 and self.grade > 0):
            raise ValueError(f"a size field needs 0 < size_near <= size_far (m), near >= 0 and grade > 0, got {self}")
        object.__setattr__(self, "points_m", tuple(tuple(float(v) for v in q) for q in np.reshape(self.points_m, (-1, 3))))

    def scaled(self, factor: float) -> "SizeField":
        near = None if self.size_near_m is None else self.size_near_m * factor
        return dataclasses.replace(self, size_far_m=self.size_far_m * factor, size_near_m=near, grade=self.grade * factor)

    def __call__(self, x) -> float:
        if not self.points_m or self.size_near_m is None:
            return self.size_far_m
        # plain floats, not numpy: gmsh calls this ~10⁵ times a mesh (its 1-D meshing most), and numpy's per-call
        # overhead made it most of the meshing time; the sums run in the order numpy sums three numbers (left to
        # right, as numpy 2 does for so short an axis), and sqrt is monotone and correctly rounded, so the sizes are the same bits
        x0, x1, x2 = (float(v) for v in x)
        d2 = min((p0 - x0) * (p0 - x0) + (p1 - x1) * (p1 - x1) + (p2 - x2) * (p2 - x2) for p0, p1, p2 in self.points_m)
        return min(self.size_far_m, self.size_near_m + self.grade * max(0.0, math.sqrt(d2) - self.near_m))


def _gmsh_volume_mesh(build, size: SizeField, threads: int, netgen: bool = False) -> TetMesh:
    """Run ``build()`` (which adds one volume to a fresh gmsh model and synchronises it), mesh it with the size
    field (Delaunay, then optimised, also by Netgen's optimiser where ``netgen``; deterministic for a fixed
    thread count) and return the tetrahedra."""
    import gmsh

    gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.NumThreads", int(threads))
        gmsh.model.add("ymlab")
        build(gmsh)
        if size.size_near_m is None or not size.points_m:  # uniform: edges between size / 3 and size
            gmsh.option.setNumber("Mesh.MeshSizeMax", size.size_far_m)
            gmsh.option.setNumber("Mesh.MeshSizeMin", size.size_far_m / 3)
        else:
            gmsh.model.mesh.setSizeCallback(lambda dim, tag, x, y, z, lc: size((x, y, z)))
            for option in ("Mesh.MeshSizeExtendFromBoundary", "Mesh.MeshSizeFromPoints", "Mesh.MeshSizeFromCurvature"):
                gmsh.option.setNumber(option, 0)
        gmsh.option.setNumber("Mesh.Algorithm3D", 1)
        gmsh.option.setNumber("Mesh.Optimize", 1)
        gmsh.option.setNumber("Mesh.OptimizeNetgen", int(netgen))
        gmsh.model.mesh.generate(3)
        tags, coords, _ = gmsh.model.mesh.getNodes()
        _, conn = gmsh.model.mesh.getElementsByType(4)
    finally:
        gmsh.finalize()
    if len(conn) == 0:
        raise RuntimeError("gmsh produced no tetrahedra for this surface")
    index = np.full(int(tags.max()) + 1, -1)
    index[tags.astype(np.int64)] = np.arange(len(tags))
    return _compact(coords.reshape(-1, 3), index[conn.astype(np.int64).reshape(-1, 4)])


def gmsh_tetrahedralize(surface: trimesh.Trimesh, size_m: float | SizeField, threads: int = 1, netgen: bool = False,
                        patches: np.ndarray | None = None) -> TetMesh:
    """Tetrahedralise a closed surface with gmsh, target edge length ``size_m`` (m, or a :class:`SizeField`
    that refines around points, e.g. a grasp's contacts).

    The surface is classified into patches and reparametrised, so gmsh remeshes it at the target size too. An
    independent mesher from fTetWild, and deterministic for a fixed thread count: used where a mesh must not be
    fTetWild's (stress and convergence studies, references). ``netgen`` adds Netgen's optimiser (about 3 × the
    time), which removes the slivers gmsh's own optimiser leaves on some surfaces. ``patches`` (one label per
    face, e.g. from :func:`cut_surface`) fixes the patches instead: their boundaries become lines of mesh edges
    (the curves between them built by :func:`patch_curves`, so that mesh is deterministic too).
    """
    if not surface.is_watertight:
        raise ValueError("gmsh_tetrahedralize needs a closed (watertight) surface")
    size = size_m if isinstance(size_m, SizeField) else SizeField(float(size_m))
    V = np.asarray(surface.vertices, float)
    F = np.asarray(surface.faces, np.int64)
    if patches is not None and np.shape(patches) != (len(F),):
        raise ValueError(f"patches needs one label per face ({len(F)}), got shape {np.shape(patches)}")

    if patches is not None and len(np.unique(patches)) == 1:
        patches = None  # one patch: no curves to keep

    def build(gmsh):
        if patches is None:
            s = gmsh.model.addDiscreteEntity(2)
            gmsh.model.mesh.addNodes(2, s, np.arange(1, len(V) + 1), V.ravel())
            gmsh.model.mesh.addElementsByType(s, 2, [], (F + 1).ravel())
            gmsh.model.mesh.classifySurfaces(np.pi, True, True, np.pi)
        else:
            _add_patch_entities(gmsh, V, F, np.asarray(patches))
        gmsh.model.mesh.createGeometry()
        loop = gmsh.model.geo.addSurfaceLoop([t for _, t in gmsh.model.getEntities(2)])
        gmsh.model.geo.addVolume([loop])
        gmsh.model.geo.synchronize()

    return _gmsh_volume_mesh(build, size, threads, netgen)


def patch_curves(faces, patches) -> tuple[list, list]:
    """The curves where a closed surface's patches meet (``patches``: one label per face): each an ordered chain of
    vertex indices along edges between the same two patches, running from its smaller end vertex, between corners
    (vertices where three or more patches meet, or where the boundary between two patches touches itself). A
    closed chain (a loop through no corner, started at its smallest vertex, or back at the corner it left) is split
    halfway round. Returns (corner vertices, sorted; curves as (label pair, chain), in a fixed order). The order
    depends only on the faces and labels, so gmsh meshes built on it are the same on every run. A patch that meets
    no other (a separate closed component) is refused."""
    from collections import defaultdict

    F = np.asarray(faces, np.int64)
    labels = np.asarray(patches)
    e = np.sort(np.stack([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]], axis=1).reshape(-1, 2), axis=1)
    face = np.repeat(np.arange(len(F)), 3)
    order = np.lexsort((e[:, 1], e[:, 0]))
    e, face = e[order], face[order]
    if len(e) % 2 or not (e[0::2] == e[1::2]).all() or (len(e) > 2 and (e[2::2] == e[:-2:2]).all(axis=1).any()):
        raise ValueError("patch_curves needs a closed surface whose every edge joins exactly two faces")
    a, b = labels[face[0::2]], labels[face[1::2]]
    between = a != b
    edges = e[0::2][between]
    pairs = [(int(min(x, y)), int(max(x, y))) for x, y in zip(a[between], b[between])]
    incident = defaultdict(list)
    for k, (u, v) in enumerate(edges):
        incident[int(u)].append(k)
        incident[int(v)].append(k)

    def corner(v):
        ks = incident[v]
        return len(ks) != 2 or pairs[ks[0]] != pairs[ks[1]]

    def other(v, k):
        u, w = (int(x) for x in edges[k])
        return w if u == v else u

    used = np.zeros(len(edges), bool)

    def walk(start, k):
        chain, v = [start], start
        while True:
            used[k] = True
            v = other(v, k)
            chain.append(v)
            if v == start or corner(v):
                return chain
            k = next(j for j in incident[v] if not used[j])

    corners = {v for v in incident if corner(v)}
    chains = []
    for v in sorted(corners):
        for k in sorted(incident[v], key=lambda j: other(v, j)):
            if not used[k]:
                chains.append((pairs[k], walk(v, k)))
    for k in np.argsort(edges.min(axis=1), kind="stable"):  # loops that meet no corner
        if not used[k]:
            v = int(edges[k].min())
            j = min((i for i in incident[v] if not used[i]), key=lambda i: other(v, i))
            chains.append((pairs[j], walk(v, j)))
    curves = []
    for pair, chain in chains:
        if chain[0] == chain[-1]:  # closed: two curves between its first vertex and the one halfway round
            half = len(chain) // 2
            corners.update((chain[0], chain[half]))
            curves += [(pair, chain[:half + 1]), (pair, chain[half:])]
        else:
            curves.append((pair, chain))
    curves = [(pair, c if c[0] < c[-1] else c[::-1]) for pair, c in curves]
    curves.sort(key=lambda pc: (pc[1][0], pc[1][-1], pc[1][1]))
    alone = set(np.unique(labels).tolist()) - {label for pair, _ in curves for label in pair}
    if alone and len(np.unique(labels)) > 1:
        raise ValueError(f"patches {sorted(alone)} meet no other patch (a separate closed piece of the surface)")
    return sorted(corners), curves


def _add_patch_entities(gmsh, V, F, patches):
    """Discrete gmsh points, curves and surfaces for a surface's patches (:func:`patch_curves`), each node on the
    lowest-dimensional entity it lies on: what gmsh's createTopology does, in an order fixed by the input."""
    corners, curves = patch_curves(F, patches)
    entity = np.full(len(V), -1)
    point_tag = {v: i + 1 for i, v in enumerate(corners)}
    for v, tag in point_tag.items():
        gmsh.model.addDiscreteEntity(0, tag)
        gmsh.model.mesh.addNodes(0, tag, [v + 1], V[v])
        gmsh.model.mesh.addElementsByType(tag, 15, [], [v + 1])
        entity[v] = 0
    bounding = {label: [] for label in np.unique(patches)}
    for tag, (pair, chain) in enumerate(curves, start=1):
        gmsh.model.addDiscreteEntity(1, tag, [point_tag[chain[0]], point_tag[chain[-1]]])
        inner = np.array(chain[1:-1], np.int64)
        if len(inner):
            gmsh.model.mesh.addNodes(1, tag, inner + 1, V[inner].ravel())
            entity[inner] = 1
        gmsh.model.mesh.addElementsByType(tag, 1, [], (np.array([chain[:-1], chain[1:]]).T + 1).ravel())
        for label in pair:
            bounding[label].append(tag)
    for tag, label in enumerate(bounding, start=1):
        gmsh.model.addDiscreteEntity(2, tag, bounding[label])
        mine = F[patches == label]
        inner = np.unique(mine)
        inner = inner[entity[inner] < 0]
        gmsh.model.mesh.addNodes(2, tag, inner + 1, V[inner].ravel())
        entity[inner] = 2
        gmsh.model.mesh.addElementsByType(tag, 2, [], (mine + 1).ravel())


def has_creases(surface: trimesh.Trimesh, crease_deg: float | None) -> bool:
    """Whether any edge of ``surface`` is sharper than ``crease_deg`` (degrees; None: never)."""
    return crease_deg is not None and bool(np.any(surface.face_adjacency_angles > np.radians(crease_deg)))


def cut_surface(surface: trimesh.Trimesh, planes, crease_deg: float | None = None) -> tuple[trimesh.Trimesh, np.ndarray]:
    """``surface`` with its triangles split where each plane (normal, point; m) crosses them, so every plane's
    trace on it is a line of edges, and a patch label per face: faces in the same connected region between the
    planes and on the same side of every plane share one. :func:`gmsh_tetrahedralize` with these ``patches``
    keeps the traces as lines of mesh edges (a pad's outline, for :func:`ymlab.references.graded_mesh`). With
    ``crease_deg``, an edge whose faces' normals differ by more than that (degrees; a box's 90° edges; between faces
    of nonzero area, on a surface that has such an edge before the cut) bounds the patches too: gmsh remeshes each patch as one smooth surface, so a crease inside a patch is cut off (a box's
    edges chamfered, and its patches' new triangles can overlap near the corners, which gmsh then cannot mesh)."""
    mesh = trimesh.Trimesh(surface.vertices, surface.faces, process=False)
    planes = [(np.asarray(n, float) / np.linalg.norm(n), np.asarray(o, float)) for n, o in planes]
    for n, o in planes:
        # trimesh counts a vertex within tol.merge of the plane as on it: put it there, or the two halves' cuts
        # would miss each other by that much
        v = np.array(mesh.vertices)
        d = (v - o) @ n
        near = np.abs(d) < 10 * trimesh.tol.merge
        v[near] -= d[near, None] * n
        mesh = trimesh.Trimesh(v, mesh.faces, process=False)
        parts = [trimesh.intersections.slice_faces_plane(mesh.vertices, mesh.faces, sign * n, o)[:2] for sign in (1.0, -1.0)]
        mesh = trimesh.Trimesh(np.vstack([parts[0][0], parts[1][0]]), np.vstack([parts[0][1], parts[1][1] + len(parts[0][0])]),
                               process=False)
        mesh.merge_vertices(digits_vertex=12)
        mesh.remove_unreferenced_vertices()
    if not mesh.is_watertight:
        raise ValueError("cutting the surface along the planes left it open (mesh it without following the planes: "
                         "graded_mesh(conform=False), squeeze --plain-mesh)")
    centroid = mesh.triangles_center
    side = np.zeros(len(mesh.faces), np.int64)
    for k, (n, o) in enumerate(planes):
        side |= ((centroid - o) @ n > 0).astype(np.int64) << k
    same = side[mesh.face_adjacency[:, 0]] == side[mesh.face_adjacency[:, 1]]
    if crease_deg is not None:
        if not 0 < crease_deg < 180:
            raise ValueError(f"crease_deg must lie in (0, 180) degrees, got {crease_deg}")
        limit = np.radians(crease_deg)
        if has_creases(surface, crease_deg):  # a surface without creases keeps the planes' patches exactly
            area = mesh.area_faces[mesh.face_adjacency]  # a face of no area has no normal (trimesh gives 0): no crease
            sound = (area > 1e-12 * np.median(mesh.area_faces)).all(axis=1)
            same &= ~(sound & (mesh.face_adjacency_angles > limit))
    regions = trimesh.graph.connected_component_labels(mesh.face_adjacency[same], node_count=len(mesh.faces))
    return mesh, regions


def gmsh_sphere(radius_m: float, size: float | SizeField, threads: int = 1) -> TetMesh:
    """Tetrahedral mesh of the exact ball of ``radius_m`` (m) about the origin (gmsh's OpenCASCADE sphere: every
    surface node lies on the sphere, its faces are the flat triangles between them, so the geometry converges
    with the mesh and no input facets lie under a contact), at ``size`` (m or a :class:`SizeField`)."""
    if not (np.isfinite(radius_m) and radius_m > 0):
        raise ValueError(f"radius_m must be positive (m), got {radius_m}")
    size = size if isinstance(size, SizeField) else SizeField(float(size))

    def build(gmsh):
        gmsh.model.occ.addSphere(0.0, 0.0, 0.0, float(radius_m))
        gmsh.model.occ.synchronize()

    return _gmsh_volume_mesh(build, size, threads)


#: gmsh's target edge length for an object, as a fraction of its bounding-box diagonal (about 3.5 mm on a 10 cm
#: object: 1.5-2.5 x the nodes of fTetWild's default mesh, in 0.2-0.5 s against fTetWild's 4-8 s).
GMSH_EDGE_LENGTH_R = 0.035
#: A gmsh mesh whose smallest dihedral angle lies below this (degrees) is made again with Netgen's optimiser.
MIN_DIHEDRAL_DEG = 5.0


def gmsh_object_mesh(surface: trimesh.Trimesh, edge_length_r: float = GMSH_EDGE_LENGTH_R) -> TetMesh:
    """gmsh's mesh of a closed surface at edge length ``edge_length_r`` x its bounding-box diagonal, made again
    with Netgen's optimiser where a dihedral angle is below :data:`MIN_DIHEDRAL_DEG` (about one surface in ten at
    the default size). Deterministic, and fast enough (well under 1 s) to need no cache. gmsh remeshes the surface
    on its own reparametrisation, which can lose volume: on the 1,000-shape dataset the mesh holds a median 0.995
    of the surface's volume, 36 of 1,000 less than 0.98 and two capsules 0.91 and 0.88 (the images and forces
    come from the mesh, so a dataset stays consistent; the shape departs from its name's)."""
    if not (np.isfinite(edge_length_r) and edge_length_r > 0):
        raise ValueError(f"edge_length_r must be positive, got {edge_length_r}")
    return gmsh_without_slivers(surface, edge_length_r * float(np.linalg.norm(surface.extents)))


def gmsh_without_slivers(surface: trimesh.Trimesh, size_m: float | SizeField, patches: np.ndarray | None = None) -> TetMesh:
    """:func:`gmsh_tetrahedralize` at ``size_m`` (with its ``patches``), made again with Netgen's optimiser where a
    dihedral angle is below :data:`MIN_DIHEDRAL_DEG`; a RuntimeWarning where one stays below it."""
    mesh = gmsh_tetrahedralize(surface, size_m, patches=patches)
    if float(mesh.min_dihedral_deg().min()) < MIN_DIHEDRAL_DEG:
        mesh = gmsh_tetrahedralize(surface, size_m, netgen=True, patches=patches)
        worst = float(mesh.min_dihedral_deg().min())
        if worst < MIN_DIHEDRAL_DEG:
            import warnings

            warnings.warn(f"gmsh's mesh keeps a dihedral angle of {worst:.2g} degrees after Netgen's optimiser (below "
                          f"{MIN_DIHEDRAL_DEG:g}); its stiffness may be poorly conditioned", RuntimeWarning, stacklevel=3)
    return mesh


def _curved_mesh(surface: trimesh.Trimesh, mesher: str, edge_length_r: float | None, cache_dir) -> TetMesh:
    """A closed surface's mesh by ``mesher`` (:data:`MESHERS`) at ``edge_length_r`` (None: that mesher's default)."""
    if mesher not in MESHERS:
        raise ValueError(f"unknown mesher {mesher!r}; choose one of {MESHERS}")
    if mesher == "gmsh":
        return gmsh_object_mesh(surface, GMSH_EDGE_LENGTH_R if edge_length_r is None else edge_length_r)
    return tetrahedralize(surface, edge_length_r=DEFAULT_EDGE_LENGTH_R if edge_length_r is None else edge_length_r, cache_dir=cache_dir)


def object_mesh(name: str, edge_length_r: float | None = None, cache_dir: str | Path | None = DEFAULT_CACHE,
                mesher: str = "ftetwild") -> TetMesh:
    """The tetrahedral mesh ymlab uses for a synthetic object (the four, or a family member ``"<kind>-<seed>"``).

    Curved objects go through fTetWild (:func:`tetrahedralize`, ``edge_length_r`` default
    :data:`DEFAULT_EDGE_LENGTH_R`) or, with ``mesher="gmsh"``, gmsh (:func:`gmsh_object_mesh`, default
    :data:`GMSH_EDGE_LENGTH_R`). fTetWild coarsens flat faces to a few large triangles, which leaves the thin
    pads too few nodes to touch on the rectangle, so the rectangle gets a structured mesh of cubes (6 tetrahedra
    each), exact in shape and the same on every run, of side ``edge_length_r`` x diagonal / 2 for fTetWild's
    default (5 mm) and ``edge_length_r`` x diagonal for gmsh's.
    """
    surface = make_object(name)
    if name == "rectangle" and mesher in MESHERS:
        r = (DEFAULT_EDGE_LENGTH_R if mesher == "ftetwild" else GMSH_EDGE_LENGTH_R) if edge_length_r is None else edge_length_r
        h = r * float(np.linalg.norm(surface.extents)) / (2 if mesher == "ftetwild" else 1)
        return box_tet_mesh(surface.extents, np.maximum(1, np.round(surface.extents / h)).astype(int))
    return _curved_mesh(surface, mesher, edge_length_r, cache_dir)


def mesh_for(spec: str, scale: float = 1.0, edge_length_r: float | None = None, cache_dir: str | Path | None = DEFAULT_CACHE,
             mesher: str = "ftetwild") -> TetMesh:
    """The tetrahedral mesh of a built-in object (:func:`object_mesh`) or of a user's mesh file times ``scale``
    (by ``mesher``: :func:`tetrahedralize` or :func:`gmsh_object_mesh`)."""
    if is_object_name(spec):
        return object_mesh(spec, edge_length_r=edge_length_r, cache_dir=cache_dir, mesher=mesher)
    return _curved_mesh(load_surface(spec, scale), mesher, edge_length_r, cache_dir)

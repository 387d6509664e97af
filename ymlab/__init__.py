"""ymlab: estimating Young's modulus of soft objects from a robot's squeeze.

One module per pipeline stage; the numbered notebooks in ``notebooks/`` walk through them in order, and
``studies/`` holds the research behind them.

- :mod:`ymlab.objects`: the thesis's four synthetic objects, the procedural family, loading your own meshes
- :mod:`ymlab.meshes`: tetrahedral meshes (fTetWild, gmsh), quality, the structured box mesh
- :mod:`ymlab.configs`: the shared configurations (ν checks, camera, squeeze), light to import
- :mod:`ymlab.gripper`: the thin gripper's pad geometry, the grasp frame and the gripper base's rotation
- :mod:`ymlab.fem`: the quasi-static FEM squeeze with exact contact and Coulomb friction
- :mod:`ymlab.grasps`: one :class:`Grasp` type, antipodal grasp sampling and grasp files (HDF5)
- :mod:`ymlab.forces`: the force-sensor model and Butterworth force extraction
- :mod:`ymlab.simulation`: one squeeze sample in SAPIEN (gripper, drives, depth camera) coupled to the FEM
- :mod:`ymlab.sensors`: sensor noise after simulation (force through the extraction, depth)
- :mod:`ymlab.store`: the dataset folder on disk, atomic writes, the cache's location
- :mod:`ymlab.dataset`: dataset generation (local processes or Dask), the torch dataset, splits
- :mod:`ymlab.model`: the Siamese regressor
- :mod:`ymlab.training`: training, checkpoints, evaluation of a run on any dataset
- :mod:`ymlab.analysis`: chapter 5's tables and tests, the model-based baseline
- :mod:`ymlab.estimate`: E (and ν) from your own measurements with a trained model; reading depth images and force traces
- :mod:`ymlab.physics`: E with a 95 % interval from the object's surface and one squeeze (the physics route)
- :mod:`ymlab.pose`: the grasp registered on the initial depth image
- :mod:`ymlab.threads`: how many BLAS threads the small solves use
- :mod:`ymlab.vulkan`: a CPU Vulkan device (Mesa lavapipe) for SAPIEN's renderer
- :mod:`ymlab.runner`: executing the notebooks with papermill
"""
import importlib

#: The top-level names and the module each comes from; imported on first use (PEP 562), so that
#: ``import ymlab.training`` loads neither the FEM nor SAPIEN.
_LAZY = {
    "FEMSqueezeResult": "fem", "Material": "fem", "SqueezeStep": "fem", "fem_squeeze": ("fem", "squeeze"),
    "PadGeometry": "gripper", "grasp_frame": "gripper",
    "TetMesh": "meshes", "box_tet_mesh": "meshes", "object_mesh": "meshes", "tetrahedralize": "meshes",
    "OBJECT_NAMES": "objects", "load_object": "objects", "make_object": "objects", "write_objects": "objects",
    "Grasp": "grasps", "SqueezeConfig": "configs",
    "SimObject": "simulation", "SqueezeResult": "simulation", "simulate_sample": "simulation",
    "Priors": "configs", "estimate_from_surface": "physics", "load_surface": "objects",
}


def __dir__():
    return sorted(set(globals()) | set(_LAZY))


def __getattr__(name):
    if name not in _LAZY:
        raise AttributeError(f"module 'ymlab' has no attribute {name!r}")
    module, attr = _LAZY[name] if isinstance(_LAZY[name], tuple) else (_LAZY[name], name)
    value = getattr(importlib.import_module(f".{module}", __name__), attr)
    globals()[name] = value
    return value


__version__ = "0.1.0"

__all__ = [
    "FEMSqueezeResult",
    "Grasp",
    "SimObject",
    "SqueezeConfig",
    "SqueezeResult",
    "fem_squeeze",
    "Material",
    "OBJECT_NAMES",
    "Priors",
    "PadGeometry",
    "SqueezeStep",
    "TetMesh",
    "box_tet_mesh",
    "estimate_from_surface",
    "grasp_frame",
    "load_object",
    "load_surface",
    "make_object",
    "object_mesh",
    "simulate_sample",
    "tetrahedralize",
    "write_objects",
]

"""ymlab: estimating Young's modulus of soft objects from a robot's squeeze.

One module per pipeline stage; the numbered notebooks in ``notebooks/`` walk through them in order.

- :mod:`ymlab.objects`: the thesis's four synthetic objects, the procedural family, loading your own meshes
- :mod:`ymlab.meshes`: tetrahedral meshes (fTetWild, gmsh), quality, the structured box mesh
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
- :mod:`ymlab.estimate`: E (and ν) from your own measurements
- :mod:`ymlab.threads`: how many BLAS threads the small solves use
- :mod:`ymlab.vulkan`: a CPU Vulkan device (Mesa lavapipe) for SAPIEN's renderer
- :mod:`ymlab.runner`: executing the notebooks with papermill
"""
from .fem import FEMSqueezeResult, Material, SqueezeStep
from .fem import squeeze as fem_squeeze
from .gripper import PadGeometry, grasp_frame
from .meshes import TetMesh, box_tet_mesh, object_mesh, tetrahedralize
from .objects import OBJECT_NAMES, load_object, make_object, write_objects
from .grasps import Grasp
from .simulation import SimObject, SqueezeConfig, SqueezeResult, simulate_sample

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
    "PadGeometry",
    "SqueezeStep",
    "TetMesh",
    "box_tet_mesh",
    "grasp_frame",
    "load_object",
    "make_object",
    "object_mesh",
    "simulate_sample",
    "tetrahedralize",
    "write_objects",
]

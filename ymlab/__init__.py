"""ymlab: estimating Young's modulus of soft objects from a robot's squeeze.

One module per pipeline stage; the numbered notebooks in ``notebooks/`` walk through them in order.

- :mod:`ymlab.objects`: the thesis's four synthetic objects and loading of your own meshes
- :mod:`ymlab.meshes`: tetrahedral meshes (fTetWild), quality, the structured box mesh
- :mod:`ymlab.gripper`: the thin gripper's pad geometry and the grasp frame
- :mod:`ymlab.fem`: the quasi-static FEM squeeze with exact contact and Coulomb friction
- :mod:`ymlab.runner`: executing the notebooks with papermill
"""
from .fem import FEMSqueezeResult, Material, SqueezeStep, squeeze
from .gripper import PadGeometry, grasp_frame
from .meshes import TetMesh, box_tet_mesh, object_mesh, tetrahedralize
from .objects import OBJECT_NAMES, load_object, make_object, write_objects

__version__ = "0.1.0"

__all__ = [
    "FEMSqueezeResult",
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
    "squeeze",
    "tetrahedralize",
    "write_objects",
]

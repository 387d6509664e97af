import pytest

from ymlab.meshes import box_tet_mesh, tetrahedralize
from ymlab.objects import make_object


@pytest.fixture(scope="session")
def lemon_mesh():
    return tetrahedralize(make_object("lemon"))


@pytest.fixture(scope="session")
def cube_mesh():
    """A 2 cm cube, 4 x 4 x 4 hexahedra split into 384 tetrahedra."""
    return box_tet_mesh((0.02, 0.02, 0.02), (4, 4, 4))

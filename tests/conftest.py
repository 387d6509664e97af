import pytest
from filelock import FileLock

from ymlab.meshes import box_tet_mesh, tetrahedralize
from ymlab.objects import make_object


@pytest.fixture(scope="session")
def lemon_mesh():
    return tetrahedralize(make_object("lemon"))


@pytest.fixture(scope="session")
def cube_mesh():
    """A 2 cm cube, 4 x 4 x 4 hexahedra split into 384 tetrahedra."""
    return box_tet_mesh((0.02, 0.02, 0.02), (4, 4, 4))


def _made_once(tmp_path_factory, worker_id, name, make):
    """``<folder>/data`` made by ``make(folder)`` once per test session: under pytest-xdist the workers share it (made
    by whichever comes first, under a file lock, in the session's base folder); tests copy it before changing it."""
    if worker_id == "master":
        folder = tmp_path_factory.mktemp(name) / "data"
        make(folder)
        return folder
    root = tmp_path_factory.getbasetemp().parent  # the session's folder, above each worker's own
    folder = root / name / "data"
    with FileLock(str(root / f"{name}.lock")):
        if not (folder / "index.csv").exists():
            make(folder)
    return folder


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory, worker_id):
    """24 squeeze samples on two objects with 64² images (for training tests)."""
    from ymlab.dataset import DatasetConfig, generate
    from ymlab.simulation import CameraConfig, SqueezeConfig

    config = DatasetConfig(
        objects=("lemon", "orange"),
        samples_per_object=12,
        grasps_per_object=2,
        squeeze=SqueezeConfig(camera=CameraConfig(width_px=64, height_px=64)),
        seed=2,
    )
    return _made_once(tmp_path_factory, worker_id, "train", lambda folder: generate(folder, config, workers=1, progress=False))


@pytest.fixture(scope="session")
def tiny_nu_dataset(tmp_path_factory, worker_id):
    """12 samples on the lemon with ν drawn on [0.2, 0.45] (4 FEM solves per grasp) and 64² images."""
    from ymlab.dataset import DatasetConfig, generate
    from ymlab.simulation import CameraConfig, SqueezeConfig

    config = DatasetConfig(
        objects=("lemon",), samples_per_object=12, grasps_per_object=2, nu_range=(0.2, 0.45), nu_grid_points=4,
        squeeze=SqueezeConfig(camera=CameraConfig(width_px=64, height_px=64)), seed=3,
    )
    return _made_once(tmp_path_factory, worker_id, "nu", lambda folder: generate(folder, config, workers=1, progress=False))

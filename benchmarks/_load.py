"""Helpers shared by the benchmarks: a second process that keeps one core busy; the peak memory of the
worker processes; notebook 20's grasps and its reference."""
import contextlib
import subprocess
import sys
import threading
import time


@contextlib.contextmanager
def busy_core():
    """A second process spinning on one core for the duration of the block."""
    p = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    time.sleep(0.3)
    try:
        yield
    finally:
        p.kill()
        p.wait()


@contextlib.contextmanager
def peak_worker_rss():
    """Yields a dict whose ``"bytes"`` is, after the block, the largest resident memory any child process had
    (sampled every 0.5 s)."""
    import psutil

    peak = {"bytes": 0}
    stop = threading.Event()

    def watch():
        me = psutil.Process()
        while not stop.is_set():
            for child in me.children(recursive=True):
                try:
                    peak["bytes"] = max(peak["bytes"], child.memory_info().rss)
                except psutil.Error:
                    pass
            time.sleep(0.5)

    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    try:
        yield peak
    finally:
        stop.set()
        thread.join()


def fresh_folder(folder: str | None) -> tuple:
    """(an empty dataset folder to write, whether it is to be kept): ``folder`` emptied where given (it is the
    result), else a new temporary one."""
    import shutil
    import tempfile
    from pathlib import Path

    path = Path(folder) if folder else Path(tempfile.mkdtemp(prefix="ymlab-bench-")) / "dataset"
    if path.exists():
        shutil.rmtree(path)
    return path, bool(folder)


def notebook20_cases(which: str, objects=("banana", "lemon", "orange", "rectangle")):
    """(object name, sampler, grasp index) of the grasps to squeeze: notebook 20's 22 (``"notebook20"``: 3 per thesis
    object, thesis sampler seed 1, and the first grasp of the family's first 10 members, broad sampler μ = 0.3) or
    its 12 on the thesis's objects alone (``"thesis"``) or the first per thesis object (``"first"``)."""
    from ymlab.configs import SqueezeConfig
    from ymlab.dataset import family_dataset_config, max_grasp_width_m
    from ymlab.grasps import GraspSamplerConfig

    thesis = GraspSamplerConfig(n_grasps=3, seed=1)
    if which == "first":
        return [(name, thesis, 0) for name in objects]
    if which == "thesis":
        return [(name, thesis, k) for name in objects for k in range(3)]
    family = GraspSamplerConfig(n_grasps=1, mu=0.3, seed=1, max_width_m=max_grasp_width_m(SqueezeConfig()))
    return ([(name, thesis, k) for name in objects for k in range(3)]
            + [(name, family, 0) for name in family_dataset_config(10).objects])


def notebook20_reference() -> dict:
    """Notebook 20's reference force per pascal (N/Pa) by (object name, grasp index): ``g_reference`` of the committed
    ``figures/20_five_levels.csv`` (the five-level Richardson value where reliable, else the fixed order on the
    0.71 + 0.5 mm pair); empty where the table is missing."""
    from pathlib import Path

    import pandas as pd

    table = Path(__file__).resolve().parents[1] / "figures" / "20_five_levels.csv"
    if not table.exists():
        return {}
    ref = pd.read_csv(table)
    return {(name, int(grasp)): float(g) for name, grasp, g in zip(ref.object, ref.grasp, ref.g_reference)}

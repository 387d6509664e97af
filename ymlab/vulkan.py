"""A Vulkan device for SAPIEN's renderer on a machine without a GPU.

SAPIEN 3 renders only on a Vulkan device with ``descriptorBindingPartiallyBound`` and friends; Debian 12's
Mesa 22 lavapipe lacks them, Mesa 25 lavapipe (Debian bookworm-backports) has them. ``setup`` downloads
that driver and whatever it needs that the system lacks into ``.mesa/`` of the repository with a private apt
configuration (the system's package configuration is not touched), unpacks it there and writes an ICD file.
:func:`configure` (called by ymlab before SAPIEN renders) points the Vulkan loader at it and preloads its
libraries; a machine whose own Vulkan works is left alone (``setup`` checks first).

Command line: ``python -m ymlab.vulkan setup | probe | status``.
"""
from __future__ import annotations

import ctypes
import json
import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MESA = Path(os.environ.get("YMLAB_MESA_DIR", ROOT / ".mesa"))
BACKPORTS = ["mesa-vulkan-drivers", "libdrm2", "libdrm-amdgpu1", "libdrm-common"]
_configured = False


def _libdir() -> Path:
    return MESA / "root" / "usr" / "lib" / "x86_64-linux-gnu"


def state() -> str:
    """'system' (the machine's Vulkan works), 'local' (ymlab's lavapipe in .mesa/), or 'none'."""
    ready = MESA / "ready"
    return ready.read_text().strip() if ready.exists() else "none"


def configure() -> str:
    """Point the Vulkan loader at ymlab's lavapipe unless the user or the machine has its own; returns the mode."""
    global _configured
    import warnings

    # SAPIEN looks for libvulkan in the system's paths first and says so; its bundled loader works
    warnings.filterwarnings("ignore", message="Failed to find system libvulkan")
    mode = "user" if os.environ.get("VK_ICD_FILENAMES") or os.environ.get("YMLAB_VULKAN") == "system" else state()
    if mode == "local" and not _configured:
        os.environ["VK_ICD_FILENAMES"] = str(MESA / "lvp_icd.json")
        pending = sorted(p for p in _libdir().glob("lib*.so.*") if not p.name.startswith(("libvulkan_", "libVkLayer")))
        for _ in range(len(pending) + 1):  # load in any order that satisfies their dependencies
            failed = []
            for p in pending:
                try:
                    ctypes.CDLL(str(p), mode=ctypes.RTLD_GLOBAL)
                except OSError:
                    failed.append(p)
            if not failed or len(failed) == len(pending):
                break
            pending = failed
        _configured = True
    return mode


def probe() -> float:
    """Render one 64² depth frame with SAPIEN; returns the depth (m) at the centre of a box 0.1 m away."""
    configure()
    import numpy as np
    import sapien

    sapien.render.set_camera_shader_dir("minimal")
    scene = sapien.Scene()
    b = scene.create_actor_builder()
    b.add_box_visual(half_size=[0.02, 0.02, 0.02])
    box = b.build_kinematic()
    box.set_pose(sapien.Pose([0.12, 0, 0]))
    cam = scene.add_camera("probe", 64, 64, np.deg2rad(40), 0.01, 10.0)
    scene.update_render()
    cam.take_picture()
    d = cam.get_picture("GbufferDepth")
    n, f = 0.01, 10.0
    return float(n * f / (f - d[32, 32] * (f - n)))


def _probe_in_subprocess(system: bool) -> bool:
    env = dict(os.environ)
    if system:
        env["YMLAB_VULKAN"] = "system"
    try:
        out = subprocess.run([sys.executable, "-m", "ymlab.vulkan", "probe"], env=env, capture_output=True, text=True, timeout=300)
    except subprocess.TimeoutExpired:
        return False
    return out.returncode == 0


def _debian_archive_uri() -> str:
    """The Debian archive this machine's apt already uses (so no other host is contacted)."""
    texts = []
    for p in [Path("/etc/apt/sources.list"), *sorted(Path("/etc/apt/sources.list.d").glob("*"))]:
        if p.is_file() and p.suffix in ("", ".list", ".sources"):
            texts.append(p.read_text())
    text = "\n".join(texts)
    for block in re.split(r"\n\s*\n", text):  # deb822 stanzas
        uris = re.search(r"^URIs:\s*(\S+)", block, re.M)
        suites = re.search(r"^Suites:\s*(.+)$", block, re.M)
        if uris and suites and "bookworm" in suites.group(1).split():
            return uris.group(1)
    for line in text.splitlines():  # one-line format
        m = re.match(r"\s*deb\s+(?:\[[^\]]*\]\s+)?(\S+)\s+bookworm\s", line)
        if m:
            return m.group(1)
    raise RuntimeError("no Debian bookworm archive found in the apt sources of this machine")


def setup(force: bool = False) -> str:
    """Make SAPIEN render here: keep a working system Vulkan, else install Mesa 25 lavapipe into .mesa/."""
    if not force and state() in ("system", "local") and (state() == "system" or (MESA / "lvp_icd.json").exists()):
        return state()
    MESA.mkdir(parents=True, exist_ok=True)
    if _probe_in_subprocess(system=True):
        (MESA / "ready").write_text("system\n")
        return "system"
    uri = _debian_archive_uri()
    apt = MESA / "apt"
    for d in (apt / "lists" / "partial", apt / "cache" / "archives" / "partial", MESA / "debs"):
        d.mkdir(parents=True, exist_ok=True)
    keyring = "/usr/share/keyrings/debian-archive-keyring.gpg"
    (apt / "sources.list").write_text(
        f"deb [signed-by={keyring}] {uri} bookworm main\ndeb [signed-by={keyring}] {uri} bookworm-backports main\n"
    )
    opts = [
        f"-oDir::Etc::sourcelist={apt / 'sources.list'}",
        "-oDir::Etc::sourceparts=/nonexistent",
        f"-oDir::State::Lists={apt / 'lists'}",
        f"-oDir::Cache={apt / 'cache'}",
        "-oDebug::NoLocking=1",
        "-oAPT::Sandbox::User=root",
    ]
    subprocess.run(["apt-get", *opts, "-qq", "update"], check=True)
    deps = subprocess.run(
        ["apt-cache", *opts, "depends", "--recurse", "--no-recommends", "--no-suggests", "--no-conflicts", "--no-breaks",
         "--no-replaces", "--no-enhances", "--no-pre-depends", "mesa-vulkan-drivers/bookworm-backports"],
        check=True, capture_output=True, text=True,
    ).stdout
    names = sorted({ln.strip() for ln in deps.splitlines() if ln and not ln.startswith(" ") and not ln.startswith("<")})
    wanted = []
    for name in names:
        if name in BACKPORTS:
            wanted.append(f"{name}/bookworm-backports")
            continue
        status = subprocess.run(["dpkg-query", "-W", "-f=${Status}", name], capture_output=True, text=True).stdout
        if "install ok installed" not in status and name.startswith("lib"):
            wanted.append(name)
    subprocess.run(["apt-get", *opts, "-qq", "download", *wanted], check=True, cwd=MESA / "debs")
    root = MESA / "root"
    for deb in sorted((MESA / "debs").glob("*.deb")):
        subprocess.run(["dpkg-deb", "-x", str(deb), str(root)], check=True)
    icd = json.loads((root / "usr/share/vulkan/icd.d/lvp_icd.json").read_text())
    icd["ICD"]["library_path"] = str(_libdir() / "libvulkan_lvp.so")
    (MESA / "lvp_icd.json").write_text(json.dumps(icd, indent=2))
    (MESA / "ready").write_text("local\n")
    if not _probe_in_subprocess(system=False):
        (MESA / "ready").unlink()
        raise RuntimeError("Mesa lavapipe was unpacked into .mesa/ but SAPIEN still cannot render with it")
    return "local"


def main(argv=None):
    cmd = (argv or sys.argv[1:] or ["status"])[0]
    if cmd == "probe":
        depth = probe()
        print(f"rendered: depth at centre {depth:.4f} m")
        return 0 if abs(depth - 0.10) < 1e-3 else 1
    if cmd == "setup":
        print(f"SAPIEN rendering: {setup(force='--force' in (argv or sys.argv[1:]))}")
        return 0
    print(f"SAPIEN rendering: {state()} ({MESA})")
    return 0


if __name__ == "__main__":
    sys.exit(main())

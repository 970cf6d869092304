"""A virtual environment per stretch_body release, for the tests that run the hardware rig with
an older stretch_body than the one installed (0.7.31).

Each holds that release of stretch_body and what it imports that the tool's environment lacks
(installed from the package registry, stretch_body itself ``--no-deps``: the old releases pin
packages with no wheel for this Python, e.g. matplotlib 3.5.0), and sees the tool's environment
after its own packages (a ``.pth`` line adding the running interpreter's site-packages, with
their ``.pth`` files: the tool's editable install), so its stretch_body is the one imported.
"""

from __future__ import annotations

import os
import subprocess
import sys
import sysconfig
from pathlib import Path

EVERY_RELEASE = os.environ.get("SKINGRIP_TEST_EVERY_RELEASE") == "1"
"""Set by .ci/run: the slow tests that run for one release in the default test command run for
every supported one (0.5.7, 0.6.8, 0.7.31) in CI."""


def every_release_or(*default: str) -> tuple[str, ...]:
    """The releases a slow per-release test runs for: ``default`` here, every supported one in CI."""
    from skingrip_cli.stretch_facts import TESTED

    return TESTED if EVERY_RELEASE else default


RELEASES = {
    # what each imports on Robot()/startup() beyond the tool's test environment (its sdist's
    # robot.py, transport.py, robot_collision.py): the Dex Wrist from stretch_tool_share <= 0.3.2
    # before 0.7; 0.6 imports IPython at import time
    "0.4.33": [],
    "0.5.7": ["hello-robot-stretch-tool-share==0.3.2"],
    "0.6.8": ["hello-robot-stretch-tool-share==0.3.2", "ipython"],
}


def stretch_body_venv(base: Path, version: str) -> str:
    """The interpreter of a new environment holding stretch_body ``version`` (see the module)."""
    env = Path(base) / f"stretch-body-{version}"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(env)], check=True)
    python = env / "bin" / "python"
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               check=True, capture_output=True, text=True).stdout.strip())
    parent = sysconfig.get_paths()["purelib"]
    (site / "zz_skingrip_tool_env.pth").write_text(f"import site; site.addsitedir({parent!r})\n")
    pip = [sys.executable, "-m", "pip", "--python", str(python), "install", "--quiet", "--disable-pip-version-check"]
    subprocess.run([*pip, "--no-deps", f"hello-robot-stretch-body=={version}"], check=True)
    extra = RELEASES[version]
    tool_share = [p for p in extra if p.startswith("hello-robot-stretch-tool-share")]
    if tool_share:  # its own dependency list pins the whole Stretch stack: --no-deps
        subprocess.run([*pip, "--no-deps", *tool_share], check=True)
    rest = [p for p in extra if p not in tool_share]
    if rest:
        subprocess.run([*pip, *rest], check=True)
    return str(python)


_ROBOT_ONLY_06 = ["numpy", "pyyaml", "pyserial", "dynamixel-sdk", "psutil", "aioserial", "lxml", "networkx", "pillow",
                  "trimesh", "filelock", "ipython", "urchin"]
ROBOT_ONLY = {
    # what each release imports on Robot()/startup(), and nothing of the tool's (robot.py,
    # transport.py, robot_collision.py, pimu.py, hello_utils.py of its sdist; found by starting
    # each against the bench in an environment that held nothing else): the robot as a lab keeps it
    "0.5.7": _ROBOT_ONLY_06 + ["hello-robot-stretch-tool-share==0.3.2"],
    "0.6.8": _ROBOT_ONLY_06 + ["hello-robot-stretch-tool-share==0.3.2"],
    # 0.7's hello_utils imports pyrealsense2, cv2, click, meshio and chime at import time; its
    # collision model reads the robot's meshes from stretch_urdf (robot_collision.py)
    "0.7.31": _ROBOT_ONLY_06 + ["pyrealsense2", "opencv-python-headless", "click", "meshio", "chime",
                                "hello-robot-stretch-urdf"],
}


def robot_only_venv(base: Path, version: str) -> str:
    """The interpreter of an environment that holds stretch_body ``version`` and its imports
    only, none of the tool's packages (no .pth to the tool's environment): the robot's own
    Python beside the stretch_body the lab maintains."""
    env = Path(base) / f"robot-{version}"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(env)], check=True)
    python = env / "bin" / "python"
    pip = [sys.executable, "-m", "pip", "--python", str(python), "install", "--quiet", "--disable-pip-version-check"]
    # the Stretch packages pin the whole Stretch stack, urchin its mesh stack: --no-deps
    no_deps = [p for p in ROBOT_ONLY[version] if p.startswith("hello-robot-") or p == "urchin"]
    subprocess.run([*pip, "--no-deps", f"hello-robot-stretch-body=={version}", *no_deps], check=True)
    subprocess.run([*pip, *[p for p in ROBOT_ONLY[version] if p not in no_deps]], check=True)
    return str(python)


HIDDEN_FROM_THE_TOOL = ("stretch_body", "stretch_tool_share", "hello_robot_")


def tool_only_venv(base: Path) -> str:
    """The interpreter of an environment that holds the tool and its dependencies and no
    stretch_body: the running interpreter's site-packages seen through a directory of links to
    every entry but stretch_body's and the tool share's (their packages and metadata), so the
    tool's own environment on the robot, where stretch_body belongs to the robot's Python."""
    env = Path(base) / "tool"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(env)], check=True)
    python = env / "bin" / "python"
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               check=True, capture_output=True, text=True).stdout.strip())
    view = Path(base) / "tool-site-packages"
    view.mkdir()
    for entry in Path(sysconfig.get_paths()["purelib"]).iterdir():
        if not entry.name.lower().startswith(HIDDEN_FROM_THE_TOOL):
            (view / entry.name).symlink_to(entry)
    (site / "zz_skingrip_tool_env.pth").write_text(f"import site; site.addsitedir({str(view)!r})\n")
    return str(python)

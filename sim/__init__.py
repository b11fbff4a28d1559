"""The simulated vehicle: MuJoCo model, sensors, state estimation (see each module)."""

import os as _os
import sys as _sys

# MuJoCo picks its OpenGL backend from MUJOCO_GL when it is first imported: with no display
# the camera (sim.plant.camera) renders through EGL (Mesa's llvmpipe where there is no GPU),
# chosen here, before any module of sim imports mujoco. A MUJOCO_GL that is set is kept.
if (_sys.platform.startswith("linux") and not _os.environ.get("MUJOCO_GL")
        and not (_os.environ.get("DISPLAY") or _os.environ.get("WAYLAND_DISPLAY"))):
    _os.environ["MUJOCO_GL"] = "egl"

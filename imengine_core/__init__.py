"""IM-ENGINE core: pure library (geometry, assets, simulation, perception, physics, data).

Never imports Prefect, ``tasks`` or ``flows``.
"""

__version__ = "0.1.0"

import os as _os

# MuJoCo picks its GL backend at import time; headless machines need EGL (Mesa's
# software rasteriser). Users may still choose osmesa/glfw by setting it first.
_os.environ.setdefault("MUJOCO_GL", "egl")

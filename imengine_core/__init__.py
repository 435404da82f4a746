"""IM-ENGINE core: pure library (geometry, assets, simulation, perception, physics, data).

Never imports Prefect, ``tasks`` or ``flows``.
"""

__version__ = "0.1.0"

import os as _os

# MuJoCo picks its GL backend at import time; headless machines need EGL (Mesa's
# software rasteriser). Users may still choose osmesa/glfw by setting it first.
_os.environ.setdefault("MUJOCO_GL", "egl")
# Mesa's software rasteriser (llvmpipe) rasterises in worker threads by default. Most renders
# here are small and many (render-and-compare: ~900 views of about 100 px a side per scene),
# where handing each one to the threads costs more than it saves, so rasterise in the calling
# thread. Set LP_NUM_THREADS to override.
_os.environ.setdefault("LP_NUM_THREADS", "0")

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
# where handing each one to the threads costs more than it saves: rasterising in the calling
# thread made goal perception 5 % faster with two scenes on the two cores (6.54 -> 6.21 s a
# scene), a full 1200x896 render 60 ms slower (0.11 -> 0.17 s). Set LP_NUM_THREADS to override.
_os.environ.setdefault("LP_NUM_THREADS", "0")

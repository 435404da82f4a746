"""Simulation: MJCF assembly with MjSpec, offscreen rendering, collision queries.

``MUJOCO_GL`` must be set before ``mujoco`` is first imported; importing this
package sets it to ``egl`` (Mesa's software EGL) unless the user chose already.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

"""A test scene shared by the trajectory tests: a square peg and a close-fitting socket.

The socket's hole is 3 cm square and 6 cm deep on a base plate; the peg is 2.6 cm
square (2 mm play per side). Importing this module registers the two asset kinds.
"""

from imengine_core.assets import primitives as P
from imengine_core.assets.asset import AssetDesign, CollisionPart, VisualPart
from imengine_core.assets.registry import AssetParams, register, registry
from imengine_core.geometry.se3 import make_T

SOCKET, PEG = "_peg_test_socket", "_peg_test_peg"
GOAL = make_T(t=[0.0, 0.0, 0.0105])  # peg standing in the socket


class _Empty(AssetParams):
    pass


if SOCKET not in registry():
    @register(SOCKET, _Empty)
    def _socket(p) -> AssetDesign:
        w, h, t = 0.03, 0.06, 0.01
        parts = [P.box([0.07, 0.07, 0.01], center=(0, 0, 0.005))]
        walls = [(1, 0, (t, w + 2 * t, h)), (-1, 0, (t, w + 2 * t, h)), (0, 1, (w, t, h)), (0, -1, (w, t, h))]
        for sx, sy, ex in walls:
            parts.append(P.box(ex, center=(sx * (w + t) / 2, sy * (w + t) / 2, 0.01 + h / 2)))
        return AssetDesign([VisualPart(m) for m in parts], [CollisionPart(m, convex=True) for m in parts], mass=1.0)

    @register(PEG, _Empty)
    def _peg(p) -> AssetDesign:
        m = P.box([0.026, 0.026, 0.08], center=(0, 0, 0.04))
        return AssetDesign([VisualPart(m)], [CollisionPart(m, convex=True)], mass=0.1)

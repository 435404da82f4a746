"""Tilted rim pinches on a plate lying flat: the lower jaw on the rim's outer edge, the upper one on its top.

A plate flat on the table offers no pair of opposing faces that a parallel gripper
can reach: across the rim (closing axis horizontal) the inner jaw lands on the
plate's top, and through the rim (closing axis vertical) the approach is
horizontal, which puts the 120 mm palm into the table. The pinch that a person
uses is tilted: the gripper comes from outside the plate, down and inwards at an
angle ``tilt`` below the horizontal, so that the closing axis leans ``tilt`` from
vertical; the lower jaw closes up and inwards onto the edge where the rim's outer
face meets the underside (15-25 mm above the table on the benchmark's plates,
with the table 0.5-5 mm below the open jaw's tip on the benchmark), and the upper
jaw closes down and outwards onto the rim's top.

The pairs come from the plate's collision hull (what the physics touches), read
about its symmetry axis: the rim radius, the height of the edge under the rim,
the height of the top and the slope of the underside from the foot to the rim.
The hull's top is flat (it lids the well), and the upper jaw's tip lands on it
7-9 mm inside the rim, 1-5 mm inside the visual mesh's flat rim ring: on the
visual surface it would sit on the start of the well's slope, slightly lower.

A pair is a valid pinch when the closing force at the edge points into the edge's
cone of normals (between the underside's normal and the outer face's: ``tilt``
at least the underside slope) and the upper jaw's force lies within the friction
cone on the flat top (``tilt`` below ``atan(friction)`` less a margin). The
friction used is the pads' own coefficient (1.5 in the fallback model, which
MuJoCo takes as the pair's since it is the larger), less ``cone_margin_deg``,
not the half of it that ``antipodal_pairs`` uses: the thinnest benchmark plates
(edge 10.5 mm above the table) need 40-45 degrees of tilt for the lower jaw's
10 mm pad to stay above the table, past the 37 degrees of the halved cone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..assets.asset import Asset
from ..errors import ImEngineError


@dataclass(frozen=True)
class RimGeometry:
    """A plate's rim in its object frame (z along the symmetry axis, the foot plane z = 0) [m].

    Attributes:
        radius: rim radius.
        edge_z: height of the edge where the rim's outer face meets the underside.
        top_z: height of the rim's top.
        foot_radius: radius of the flat foot.
        underside_slope: angle of the underside from the foot to the rim edge [rad].
    """

    radius: float
    edge_z: float
    top_z: float
    foot_radius: float
    underside_slope: float


def rim_geometry(target: Asset, tol: float = 5e-4) -> RimGeometry:
    """The rim of a plate-like target from its collision hulls.

    Args:
        target: an asset whose ``symmetry_axis`` annotation (default z) is its object z axis.
        tol: radial and height tolerance that groups hull vertices into the rim ring and the foot [m].

    Raises:
        ImEngineError: the target has no collision hull or its symmetry axis is not the object z axis.
    """
    axis = np.asarray(target.annotations.axes.get("symmetry_axis", (0.0, 0.0, 1.0)), float)
    if abs(axis @ [0.0, 0.0, 1.0]) < 1.0 - 1e-6:
        raise ImEngineError(f"rim_geometry: '{target.kind}' symmetry_axis must be the object z axis, got {axis}")
    if not target.collision:
        raise ImEngineError(f"rim_geometry: '{target.kind}' has no collision hull")
    v = np.concatenate([np.asarray(h.vertices) for h in target.collision])
    rho = np.linalg.norm(v[:, :2], axis=1)
    R = float(rho.max())
    ring = v[rho > R - tol]
    z0 = float(v[:, 2].min())
    foot = rho[v[:, 2] < z0 + tol]
    edge_z, top_z, rf = float(ring[:, 2].min()), float(v[:, 2].max()), float(foot.max())
    slope = float(np.arctan2(edge_z - z0, max(R - rf, 1e-6)))
    return RimGeometry(R, edge_z, top_z, rf, slope)


def rim_pinch_pairs(
    target: Asset, tip_reach: float, tilts_deg: tuple = (25.0, 29.0, 33.0, 37.0, 41.0, 45.0), n_azimuth: int = 36,
    edge_inset: float = 0.002, lead: float = 0.0, friction: float = 1.5, cone_margin_deg: float = 10.0,
    edge_margin_deg: float = 4.0,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Contact pairs of tilted rim pinches around the plate, in ``antipodal_pairs``' format, and their depth.

    For each azimuth ``phi`` (radial unit ``u``) and tilt ``b`` the closing direction is
    ``y = -sin(b) u + cos(b) z`` (up and inwards) and the approach ``-cos(b) u - sin(b) z``. The
    lower jaw's face meets the rim edge ``radius * u + edge_z * z`` ``edge_inset`` short of the
    pad's tip. The upper jaw, sloping down towards its tip, meets the flat top first with its tip
    edge, not at the point of its face opposite the edge contact, so the opening at which it touches
    is ``w = ((top_z - edge_z) + edge_inset sin b) / cos b``, which is the pair's width, so both
    jaws touch at the same opening. The jaws are coupled and squeeze with about 2 N (the fallback
    gripper's kp of 400 N/m over a few mm), so whichever touches first holds the other off: an upper
    jaw presses the plate onto the table, and a lower one cannot tilt it (lifting the rim of a
    0.45-0.6 kg plate about its foot takes about 2 N). ``lead`` [m] moves the TCP from the balanced
    position towards the upper contact (negative: the lower). Replaying the best 3 grasps on 2 bases
    each of the 8 flat-plate scenes of the goal benchmark, both jaws touched in 47 of 47 tries with
    lead 0, 41 of 46 with +0.5 mm and 39 of 46 with -0.5 mm (IK residuals at the grasp up to 0.9 mm).

    Args:
        target: the plate.
        tip_reach: how far the pads' tips reach past the TCP along the approach axis [m].
        tilts_deg: closing-axis tilts from vertical tried [deg] (equal to the approach's angle below the
            horizontal for the top-down approach family of ``sample_grasps``).
        n_azimuth: azimuths around the rim.
        edge_inset: distance of the lower contact from the lower pad's tip [m].
        lead: TCP offset from the balanced position towards the upper contact [m].
        friction: the pads' friction coefficient.
        cone_margin_deg: the upper jaw's force stays this far inside the friction cone [deg].
        edge_margin_deg: and the lower jaw's this far inside the edge's normal cone [deg].

    Returns:
        ``centres (M, 3)`` and ``d (M, 3)`` (closing direction times the width) in the object frame [m], and
        the depth [m] at which ``sample_grasps`` must place the TCP behind ``centres`` along the approach.
    """
    g = rim_geometry(target)
    lo = np.degrees(g.underside_slope) + edge_margin_deg
    hi = np.degrees(np.arctan(friction)) - cone_margin_deg
    tilts = np.radians([t for t in tilts_deg if lo <= t <= hi])
    depth = float(tip_reach - edge_inset)
    if len(tilts) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3)), depth
    phi = np.linspace(0.0, 2 * np.pi, n_azimuth, endpoint=False)
    P, B = (a.ravel() for a in np.meshgrid(phi, tilts, indexing="ij"))
    u = np.stack([np.cos(P), np.sin(P), np.zeros_like(P)], axis=1)
    y = -np.sin(B)[:, None] * u + np.cos(B)[:, None] * np.array([0.0, 0.0, 1.0])
    c1 = g.radius * u + np.array([0.0, 0.0, g.edge_z])
    w = ((g.top_z - g.edge_z) + edge_inset * np.sin(B)) / np.cos(B)
    return c1 + (w / 2 + lead)[:, None] * y, w[:, None] * y, depth

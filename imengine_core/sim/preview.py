"""Preview pictures for people: a pose drawn over an image, a cloud next to its anchor.

These are for the report and the Prefect UI, not for perception.
"""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np

from ..geometry.camera import Camera
from .render import SceneRenderer
from .scene import SceneLayout, build_spec, compile_scene
from .view import select_view


def render_layout(layout: SceneLayout, camera: Camera, shadowsize: int | None = None) -> np.ndarray:
    """RGB ``(H, W, 3) uint8`` of ``layout`` from ``camera`` (``shadowsize``: shadow map side [px],
    else the scene's)."""
    spec = build_spec(layout, offscreen=(camera.width, camera.height))
    if shadowsize is not None:
        spec.visual.quality.shadowsize = shadowsize
    sim = compile_scene(layout, spec)
    with SceneRenderer(sim) as r:
        return r.render(camera).rgb


def with_pose(layout: SceneLayout, name: str, T_wo: np.ndarray) -> SceneLayout:
    """Copy of ``layout`` with object ``name`` moved to ``T_wo``."""
    objs = [replace(o, T_wo=np.asarray(T_wo, float)) if o.name == name else o for o in layout.objects]
    return replace(layout, objects=objs)


def pose_overlay(
    image: np.ndarray, layout: SceneLayout, name: str, T_wo: np.ndarray, camera: Camera,
    colour=(0, 255, 120), alpha: float = 0.45,
) -> np.ndarray:
    """``image`` with object ``name`` rendered at ``T_wo`` blended in and outlined.

    Args:
        image: ``(H, W, 3) uint8`` picture the pose is drawn on (e.g. the edited image).
        layout: the scene (only ``name`` is drawn).
        name: the object to draw.
        T_wo: ``(4, 4)`` its pose.
        camera: the view of ``image``.
    """
    only = replace(layout, objects=[replace(o, T_wo=np.asarray(T_wo, float), fixed=True)
                                    for o in layout.objects if o.name == name], table=None, wall=None)
    spec = build_spec(only, offscreen=(camera.width, camera.height))
    # Only the mask is drawn: the flat pass alone, without the colour pass's multisampled
    # buffer and shadow map (a full-size colour render cost ten times as much).
    spec.visual.quality.offsamples = 0
    spec.visual.quality.shadowsize = 16
    sim = compile_scene(only, spec)
    with SceneRenderer(sim) as r:
        _, seg = r.render_geometry(camera)
    mask = (seg == sim.object_ids[name]).astype(np.uint8)
    out = image.copy()
    m = mask.astype(bool)
    out[m] = ((1 - alpha) * out[m] + alpha * np.asarray(colour)).astype(np.uint8)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    cv2.drawContours(out, contours, -1, tuple(int(c) for c in colour), 2)
    return out


def cloud_on_anchor(
    layout: SceneLayout, cloud_w: np.ndarray, anchor: str = "anchor", target: str = "target",
    yaw_deg: float = 120.0, pitch_deg: float = 30.0, size: tuple[int, int] = (640, 480),
) -> np.ndarray:
    """The anchor (target hidden) from a side view with the world-frame cloud splatted on it.

    The view differs from the paper's front view on purpose: depth errors show as
    points floating off or sinking into the anchor.
    """
    keep = [o for o in layout.objects if o.name != target]
    side = replace(layout, objects=keep)
    pts = np.asarray(cloud_w, float).reshape(-1, 3)
    from .view import objects_aabb

    aabb = objects_aabb(side) if keep else np.array([pts.min(0), pts.max(0)])
    if len(pts):
        aabb = np.array([np.minimum(aabb[0], pts.min(0)), np.maximum(aabb[1], pts.max(0))])
    from .view import ViewSettings

    cam = select_view(aabb, ViewSettings(yaw_deg=yaw_deg, pitch_deg=pitch_deg, width=size[0], height=size[1], fill=0.6))
    # A 2048² shadow map is plenty for this picture's size (colours within a level of a 4096² one).
    img = render_layout(side, cam, shadowsize=2048).copy()
    if len(pts):
        uv, z = cam.project(pts)
        ok = (z > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < cam.width) & (uv[:, 1] >= 0) & (uv[:, 1] < cam.height)
        sel = np.flatnonzero(ok)
        if len(sel) > 4000:
            sel = sel[np.linspace(0, len(sel) - 1, 4000).astype(int)]
        for u, v in uv[sel]:
            cv2.circle(img, (int(u), int(v)), 2, (230, 40, 200), -1, lineType=cv2.LINE_AA)
    return img


def thumbnail(image: np.ndarray, width: int = 400) -> np.ndarray:
    """Image scaled to ``width`` pixels wide (area interpolation)."""
    h, w = image.shape[:2]
    return cv2.resize(image, (width, max(1, round(h * width / w))), interpolation=cv2.INTER_AREA)

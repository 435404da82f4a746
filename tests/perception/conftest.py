"""A small rendered goal scene for the perception tests: s0 and the goal render.

Two test-only asset kinds are registered here: a textured mug (target) and a
plain post with a peg (anchor). The goal scene moves the mug to a known pose near
the post; the tests recover that pose from pixels and depth.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import pytest
from pydantic import Field

import imengine_core  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from imengine_core.assets import primitives as P
from imengine_core.assets.asset import AssetDesign, CollisionPart, VisualPart
from imengine_core.assets.registry import AssetParams, build_asset, register, registry
from imengine_core.geometry.camera import Camera
from imengine_core.geometry.se3 import make_T, rot_x, rot_y, rot_z
from imengine_core.sim.render import RenderedScene, SceneRenderer
from imengine_core.sim.scene import SceneLayout, SceneObject, build_spec, compile_scene
from imengine_core.sim.view import objects_aabb, select_view

IMG_W, IMG_H = 640, 480


def sticker_texture(seed: int, size: int = 256) -> np.ndarray:
    """Random colourful shapes: rich corners and blobs for feature matching."""
    rng = np.random.default_rng(seed)
    img = np.full((size, size, 3), 110, np.uint8)
    for _ in range(120):
        c = tuple(int(x) for x in rng.integers(0, 255, 3))
        p = tuple(int(x) for x in rng.integers(0, size, 2))
        if rng.random() < 0.5:
            cv2.circle(img, p, int(rng.integers(4, 20)), c, -1)
        else:
            q = tuple(int(x) for x in np.clip(np.array(p) + rng.integers(-30, 30, 2), 0, size - 1))
            cv2.rectangle(img, p, q, c, -1)
    return img


class _MugParams(AssetParams):
    radius: float = Field(0.04, ge=0.03, le=0.05)
    height: float = Field(0.10, ge=0.08, le=0.12)


class _PostParams(AssetParams):
    height: float = Field(0.30, ge=0.2, le=0.4)


if "_percep_test_mug" not in registry():

    @register("_percep_test_mug", _MugParams, role="goal_target")
    def _mug(p: _MugParams) -> AssetDesign:
        body = P.with_cylindrical_uv(P.cylinder(p.radius, p.height, center=(0, 0, p.height / 2), sections=48))
        handle = P.union(P.polyline_capsules(
            P.arc_points((p.radius, 0, p.height / 2), 0.03, -np.pi / 2, np.pi / 2, 7, u=(0, 0, 1), v=(1, 0, 0)),
            0.007,
        ))
        return AssetDesign(
            visual=[VisualPart(body, texture=sticker_texture(7)), VisualPart(handle, rgba=(0.8, 0.2, 0.1, 1.0))],
            collision=[CollisionPart(P.cylinder(p.radius, p.height, center=(0, 0, p.height / 2)), convex=True)],
            mass=0.3,
        )

    @register("_percep_test_post", _PostParams, role="goal_anchor")
    def _post(p: _PostParams) -> AssetDesign:
        base = P.box((0.16, 0.16, 0.02), center=(0, 0, 0.01))
        pole = P.cylinder(0.015, p.height, center=(0, 0, p.height / 2))
        block = P.box((0.06, 0.12, 0.10), center=(0.0, 0.0, 0.2))
        parts = [base, pole, block]
        return AssetDesign(
            visual=[VisualPart(m, rgba=(0.25, 0.45, 0.75, 1.0)) for m in parts],
            collision=[CollisionPart(m, convex=True) for m in parts],
            mass=1.0,
        )


T_WA = make_T(rot_z(0.3), [0.0, 0.0, 0.0])
T_WO_START = make_T(rot_z(0.8), [0.12, 0.22, 0.0])
T_WO_GOAL = make_T(rot_z(2.1) @ rot_y(0.6) @ rot_x(0.25), [0.10, -0.12, 0.09])


@dataclass
class GoalScene:
    """Renders of the original scene (s0) and of the goal (what a perfect edit shows)."""

    s0: RenderedScene
    goal: RenderedScene
    camera: Camera
    target: object  # Asset
    anchor: object
    T_wo_goal: np.ndarray
    T_wo_start: np.ndarray


def layout_for(target, anchor, T_wo, T_wa=T_WA) -> SceneLayout:
    return SceneLayout(objects=[
        SceneObject("anchor", anchor, T_wa, fixed=True),
        SceneObject("target", target, T_wo, fixed=False),
    ])


def render_layout(layout: SceneLayout, camera: Camera) -> RenderedScene:
    sim = compile_scene(layout, build_spec(layout, offscreen=(camera.width, camera.height)))
    with SceneRenderer(sim) as r:
        return r.render(camera)


def make_goal_scene(cache_dir: str, T_wo_goal: np.ndarray = T_WO_GOAL) -> GoalScene:
    target = build_asset("_percep_test_mug", {}, cache_dir=cache_dir)
    anchor = build_asset("_percep_test_post", {}, cache_dir=cache_dir)
    lay0 = layout_for(target, anchor, T_WO_START)
    from imengine_core.sim.view import ViewSettings

    cam = select_view(objects_aabb(lay0), ViewSettings(width=IMG_W, height=IMG_H, fill=0.85))
    s0 = render_layout(lay0, cam)
    goal = render_layout(layout_for(target, anchor, T_wo_goal), cam)
    return GoalScene(s0, goal, cam, target, anchor, T_wo_goal, T_WO_START)


@pytest.fixture(scope="session")
def goal_scene(cache_dir) -> GoalScene:
    return make_goal_scene(cache_dir)

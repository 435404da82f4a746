"""Templates: the target alone under a grid of rotations, rendered at the goal view's scale and lighting."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...assets.asset import Asset
from ...errors import ImEngineError
from ...geometry.camera import Camera
from ...geometry.se3 import inv_T, make_T
from ...sim.render import SceneRenderer
from ...sim.scene import SceneLayout, SceneObject, build_spec, compile_scene


@dataclass
class Template:
    """One rendered template.

    Attributes:
        R_co: ``(3, 3)`` object-to-camera rotation of the template.
        T_co: ``(4, 4)`` object-to-template-camera transform.
        rgb: ``(S, S, 3) uint8``.
        depth: ``(S, S) float32`` z-depth [m], 0 off the object.
        mask: ``(S, S)`` bool.
        K: ``(3, 3)`` template intrinsics (goal focal length, centred principal point).
    """

    R_co: np.ndarray
    T_co: np.ndarray
    rgb: np.ndarray
    depth: np.ndarray
    mask: np.ndarray
    K: np.ndarray


class TemplateRenderer:
    """Renders the target alone under object-to-camera rotations ``R_co`` at ``distance`` on the optical axis.

    Args:
        asset: the target asset.
        focal: focal length [px] of the goal image (templates share its scale).
        distance: z of the object origin in the template camera [m].
        R_wc: camera orientation in the world (lighting as in the goal view); it must look
            downwards. Default: the paper's 45° pitch view along -x.
        margin: image side over the projected bounding-sphere diameter.
    """

    def __init__(self, asset: Asset, focal: float, distance: float, R_wc: np.ndarray | None = None,
                 margin: float = 1.15):
        self.centre = asset.mesh.bounding_sphere.primitive.center
        radius = float(asset.mesh.bounding_sphere.primitive.radius)
        S = int(np.clip(np.ceil(margin * 2 * radius * focal / max(distance - radius, 1e-3)), 32, 1024))
        self.K = np.array([[focal, 0, S / 2], [0, focal, S / 2], [0, 0, 1.0]])
        self.distance = distance
        if R_wc is None:
            from ...sim.view import view_axes

            R_wc = np.stack(view_axes(180.0, 45.0), axis=1)
        # The layout type always holds a table (top at z = 0). The template camera sits
        # 3 m below it, looking downwards as the goal view does, so the table is behind it
        # and out of view (far-away tables would stretch MuJoCo's extent-relative clip planes).
        self.T_wc = make_T(R_wc, [0.0, 0.0, -3.0])
        if R_wc[2, 2] > -0.2:
            raise ImEngineError("templates: the goal view must look downwards (R_wc forward z < -0.2)")
        self.camera = Camera(K=self.K, T_cw=inv_T(self.T_wc), width=S, height=S)
        layout = SceneLayout(objects=[SceneObject("target", asset, np.eye(4))])
        spec = build_spec(layout, offscreen=(S, S), table_texture=False)  # the table is never in view
        spec.visual.quality.shadowsize = 512  # small images need no 4k shadow map
        self.sim = compile_scene(layout, spec)
        self.renderer = SceneRenderer(self.sim)

    def render(self, R_co: np.ndarray) -> Template:
        import mujoco

        # Object origin placed so the bounding-sphere centre sits on the optical axis.
        t_co = np.array([0.0, 0.0, self.distance]) - R_co @ self.centre
        T_co = make_T(R_co, t_co)
        self.sim.set_object_pose("target", self.T_wc @ T_co)
        mujoco.mj_forward(self.sim.model, self.sim.data)
        v = self.renderer.render(self.camera)
        m = v.seg == self.sim.object_ids["target"]
        return Template(R_co, T_co, v.rgb, np.where(m, v.depth, 0.0).astype(np.float32), m, self.K)

    def close(self) -> None:
        self.renderer.close()

    def __enter__(self) -> TemplateRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def render_templates(asset: Asset, focal: float, distance: float, rotations: np.ndarray,
                     R_wc: np.ndarray | None = None, margin: float = 1.15) -> list[Template]:
    """The target under each rotation ``R_co`` of ``rotations`` ``(M, 3, 3)`` (``TemplateRenderer``)."""
    with TemplateRenderer(asset, focal, distance, R_wc, margin) as r:
        return [r.render(R_co) for R_co in rotations]

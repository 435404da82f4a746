"""Pictures of a validated ShadowHand grasp: the robot hand closed on the object.

For the report and the Prefect UI, not for perception: the hand (a mocap body at the
grasp's wrist pose, fingers at its closed joints) and the object are rendered from the
scene's camera and from a close view framed on the hand and the object.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ..assets.asset import Asset
from ..geometry.camera import Camera
from ..geometry.se3 import quat_wxyz_from_R
from ..robots.shadow_hand import ShadowHand
from ..sim.render import SceneRenderer
from ..sim.scene import SceneLayout, SceneObject, Table, build_spec, compile_scene
from ..sim.view import ViewSettings, select_view

_PREFIX = "hand/"
_OBJECT = "object"
# The close-up view ``grasp_views`` renders unless given another.
_CLOSE_VIEW = ViewSettings(yaw_deg=150.0, pitch_deg=30.0, width=480, height=360, fill=0.55)


def grasp_views(hand: ShadowHand, asset: Asset, T_wo: np.ndarray, T_wr: np.ndarray, q: np.ndarray,
                camera: Camera, close: ViewSettings = _CLOSE_VIEW) -> tuple[np.ndarray, np.ndarray]:
    """Renders the hand at wrist pose ``T_wr`` with joints ``q`` on the object at ``T_wo``.

    Args:
        hand: the loaded ShadowHand.
        asset: the object.
        T_wo: ``(4, 4)`` object pose.
        T_wr: ``(4, 4)`` wrist (palm) frame in the world.
        q: ``(nq,)`` finger joints (``hand.finger_joints``) [rad].
        camera: the scene's camera.
        close: the close view, framed on the object and the hand's keypoints.

    Returns:
        ``(scene_rgb, close_rgb)``, ``(H, W, 3) uint8`` each.
    """
    layout = SceneLayout(objects=[SceneObject(_OBJECT, asset, np.asarray(T_wo, float))], table=Table())
    spec = build_spec(layout, offscreen=(max(camera.width, close.width), max(camera.height, close.height)))
    spec.attach(hand.spec.copy(), prefix=_PREFIX, frame=spec.worldbody.add_frame())
    sim = compile_scene(layout, spec)
    m, d = sim.model, sim.data
    T_root = hand.T_w_root(np.asarray(T_wr, float))
    mocap = int(m.body_mocapid[m.body(_PREFIX + hand.root_body).id])
    d.mocap_pos[mocap] = T_root[:3, 3]
    d.mocap_quat[mocap] = quat_wxyz_from_R(T_root[:3, :3])
    q_adr = m.jnt_qposadr[[m.joint(_PREFIX + j).id for j in hand.finger_joints]]
    d.qpos[q_adr] = hand.couple(np.asarray(q, float))
    mujoco.mj_forward(m, d)
    pts = np.concatenate([hand.keypoints_w(T_wr, q), np.asarray(asset.mesh.vertices) @ T_wo[:3, :3].T + T_wo[:3, 3]])
    close_cam = select_view(np.stack([pts.min(axis=0), pts.max(axis=0)]), close)
    with SceneRenderer(sim) as r:
        return r.render(camera).rgb, r.render(close_cam).rgb

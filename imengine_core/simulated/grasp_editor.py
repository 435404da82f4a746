"""The simulated grasp editor: the offline default, drawing a functional human grasp into ``s0``.

Per edit it fits the category's functional grasp (``simulated/grasp_fit.py``), adds the hand
to the scene as a visual-only fixed body in a drawn skin colour, renders it from the camera of
``s0`` and corrupts the image photometrically exactly as the goal editor does
(``EditorConfig.photometric``).

The hand (joints, vertices, contacts, category) goes to the sealed grasp record
(``sealed/grasp_record.py``); the edited scene's true depth goes to the sealed sidecar
(``sealed/sidecar.py``), for the simulated monocular depth.
"""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

import numpy as np

from ..assets import hand as H
from ..assets.asset import Annotations, Asset, VisualPart
from ..edit import photometric
from ..edit.config import EditorConfig
from ..edit.protocol import EditedImage, EditError
from ..geometry.se3 import inv_T, transform_points
from ..sealed.grasp_record import GraspRecord, write_grasp_record
from ..sealed.sidecar import SIDECAR_DEPTH_KEY, write_sidecar
from ..sim.render import RenderedScene, SceneRenderer
from ..sim.scene import SceneLayout, SceneObject, build_spec, compile_scene
from .grasp_fit import CONTACT_TOL, GRASP_SPECS, MAX_PENETRATION, fit_grasp, fit_sdf

# Skin tones [0, 1] RGB the editor draws from (light to dark), all inside the usual YCrCb skin locus.
SKIN_TONES = np.array([[0.92, 0.74, 0.63], [0.87, 0.66, 0.54], [0.76, 0.55, 0.42], [0.60, 0.42, 0.31]])


def hand_asset(model: H.HandModel, rgba: tuple) -> Asset:
    """The posed hand as a visual-only asset (its mesh already in the frame of ``model.T_fh``'s parent)."""
    mesh = model.surface.mesh
    key = hashlib.sha1(np.ascontiguousarray(mesh.vertices).tobytes()).hexdigest()[:16]
    return Asset(kind="human_hand", params={}, key=key, visual=[VisualPart(mesh, rgba=tuple(rgba))],
                 collision=[], mass=0.0, annotations=Annotations(), rest_rotation=np.eye(3))


def contacts(asset: Asset, pose_o: H.HandPose, tol: float = CONTACT_TOL) -> dict:
    """Finger → names of the object regions its pad (object frame) is within ``tol`` [m] of."""
    pads = H.fingertip_pads(pose_o)
    return {f: sorted(k for k, r in asset.annotations.regions.items() if r.distance(pads[i])[0] <= tol)
            for i, f in enumerate(H.FINGERS)}


class SimulatedGraspEditor:
    """Simulated grasp editor for one grasp scene.

    Args:
        layout: the scene of ``s0`` (one free object named ``object``).
        category: grasp category (``GRASP_SPECS``).
        record_dir: folder that receives the sealed grasp record and sidecar.
        config: editor settings (the photometric difficulty is the goal editor's).
        target: the object's name in ``layout``.
        starts: most starts of the grasp fit (default: the category's, ``GraspSpec.starts``).
    """

    name = "simulated"

    def __init__(self, layout: SceneLayout, category: str, record_dir: str | Path,
                 config: EditorConfig | None = None, target: str = "object", starts: int | None = None):
        names = {o.name: o for o in layout.objects}
        if target not in names:
            raise EditError(f"target: no object '{target}' in the layout; objects: {sorted(names)}")
        if category not in GRASP_SPECS:
            raise EditError(f"grasp_category: unknown '{category}'; known: {', '.join(GRASP_SPECS)}")
        self.layout, self.category, self.record_dir = layout, category, Path(record_dir)
        self.config = config or EditorConfig()
        self.target_name, self._obj, self.starts = target, names[target], starts

    def edit(self, rendered: RenderedScene, prompt: str, rng: np.random.Generator) -> EditedImage:
        """Draws the functional grasp into ``s0``; writes the grasp record and sidecar to ``record_dir``."""
        cam = rendered.camera
        W, Hh = int(cam.width), int(cam.height)
        if np.asarray(rendered.rgb).shape[:2] != (Hh, W):
            raise EditError(f"rendered.rgb has shape {np.asarray(rendered.rgb).shape}, its camera says {W}x{Hh}")
        asset, T_wo = self._obj.asset, np.asarray(self._obj.T_wo, dtype=float)
        sdf = fit_sdf(asset, self.category)
        cam_o = transform_points(inv_T(T_wo), cam.T_wc[:3, 3][None])[0]
        approach = cam_o - asset.bounds.mean(axis=0)
        best = fit_grasp(asset, self.category, rng, approach_o=approach, sdf=sdf, starts=self.starts)
        if best.penetration > MAX_PENETRATION:
            raise EditError(f"grasp '{self.category}': no fit within {MAX_PENETRATION * 1e3:.0f} mm penetration "
                            f"(best {best.penetration * 1e3:.1f} mm)")
        model_o = H.HandModel(best.theta, best.T_oh)
        T_wh = T_wo @ best.T_oh
        model_w = H.HandModel(best.theta, T_wh)
        skin = SKIN_TONES[rng.integers(len(SKIN_TONES))]
        skin = np.clip(skin * rng.uniform(0.95, 1.05, 3), 0, 1)
        hand = SceneObject("hand", hand_asset(model_w, (*skin, 1.0)), np.eye(4), fixed=True)
        layout = dataclasses.replace(self.layout, objects=[*self.layout.objects, hand])
        sim = compile_scene(layout, build_spec(layout, offscreen=(max(W, 1200), max(Hh, 896))))
        with SceneRenderer(sim) as r:
            view = r.render(cam)
        image, depth = view.rgb, view.depth
        hand_mask = view.seg == view.object_ids["hand"]
        photo: dict = {}
        if self.config.photometric.enabled:
            image, params = photometric.corrupt(image, rng, **self.config.photometric.ranges())
            photo = params.to_dict()
        record = GraspRecord(
            category=self.category, theta=best.theta, T_wh=T_wh, joints_w=model_w.joints,
            vertices_w=model_w.surface.mesh.vertices, T_wo=T_wo, hand_mask=hand_mask,
            contacts=contacts(asset, model_o.pose), penetration_m=best.penetration, photometric=photo,
            extra={"target_errors_m": best.target_errors, "surface_gaps_m": best.surface_gaps,
                   "hand_pixels": int(hand_mask.sum()),
                   "skin_rgb": skin.tolist()},
        )
        write_grasp_record(self.record_dir, record)
        sidecar = {SIDECAR_DEPTH_KEY: np.ascontiguousarray(depth, dtype=np.float32)}
        write_sidecar(self.record_dir, sidecar)
        provenance = {"backend": self.name, "prompt": prompt, "resized": False, "returned_size": [W, Hh]}
        return EditedImage(image=np.ascontiguousarray(image), provenance=provenance, sidecar=sidecar)

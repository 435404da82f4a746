"""Headless offscreen rendering of a compiled scene: RGB, metric z-depth, segmentation.

MuJoCo renders through EGL (Mesa's software rasteriser on machines without a GPU);
``imengine_core`` sets ``MUJOCO_GL=egl`` before ``mujoco`` is imported. A
``SceneRenderer`` creates one GL context and one ``MjrContext`` for a scene and
renders any number of cameras with it. The GL context is the thread's shared one
(``shared_gl_context``) unless the renderer is asked for its own: a new GL context
costs the software rasteriser about 0.2-0.3 s (its shaders are compiled per context),
a new ``MjrContext`` in an existing one a few hundredths of that, and the images are
the same to the bit.

Cameras are given in the OpenCV convention (``geometry/camera.py``): the view is
converted once, here, into MuJoCo's OpenGL camera (looking down its -z axis with
y up) by writing the ``mjvGLCamera`` of the scene directly, so any pose (roll
included) and any principal point can be rendered exactly.

Outputs:
    rgb: ``(H, W, 3) uint8``.
    depth: ``(H, W) float32`` z-depth along the optical axis [m]; pixels that show
        no geometry (the background, and the skybox) read 0.
    seg: ``(H, W) int32`` segmentation ids (0 background, 1 table, 2 wall, 3..
        objects, see ``sim/scene.py``), mapped from geom ids through
        ``SimScene.geom_object_id``.
"""

from __future__ import annotations

import os
import threading
from dataclasses import dataclass

import cv2
import mujoco
import numpy as np
from OpenGL import GL  # mujoco's own dependency; after mujoco, which chose its platform (EGL)

from ..errors import SimulationError
from ..geometry.camera import R_MJ_FROM_CV, Camera
from .scene import SimScene


@dataclass
class RenderedScene:
    """One rendered view of a scene.

    Attributes:
        rgb: ``(H, W, 3) uint8`` colour image.
        depth: ``(H, W) float32`` z-depth [m]; 0 where no geometry was hit.
        seg: ``(H, W) int32`` segmentation ids.
        camera: intrinsics and extrinsics (OpenCV axes) of the view.
        object_ids: segmentation id of every named thing in the scene
            (``background``, ``table``, ``wall``, ``anchor``, ``target``…).
    """

    rgb: np.ndarray
    depth: np.ndarray
    seg: np.ndarray
    camera: Camera
    object_ids: dict[str, int]

    def mask(self, name: str) -> np.ndarray:
        """Boolean ``(H, W)`` mask of the pixels showing ``name``."""
        if name not in self.object_ids:
            raise SimulationError(f"no object '{name}' in the render; known: {sorted(self.object_ids)}")
        return self.seg == self.object_ids[name]


def _free_camera_like(T_wc: np.ndarray) -> mujoco.MjvCamera:
    """A free ``MjvCamera`` with the position and viewing direction of ``T_wc``.

    MuJoCo places the headlight from this camera; its roll is fixed afterwards
    when the OpenGL camera is overwritten.
    """
    pos, fwd = T_wc[:3, 3], T_wc[:3, 2]
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.distance = 1.0
    cam.lookat[:] = pos + fwd
    cam.azimuth = float(np.degrees(np.arctan2(fwd[1], fwd[0])))
    cam.elevation = float(np.degrees(np.arcsin(np.clip(fwd[2], -1.0, 1.0))))
    return cam


_THREAD_GL = threading.local()
_FORKED_CONTEXTS: list = []  # contexts a forked process inherited: kept, never freed or used


def shared_gl_context() -> mujoco.GLContext:
    """This thread's shared GL context, made on first use and kept until the thread ends.

    ``SceneRenderer`` renders in it by default: exactly what a renderer with its own context
    renders, without paying for a new context. A GL context is current on one thread at a
    time, so each thread has its own; a renderer must render on the thread that made it.
    A process forked from one that held a context makes its own (the parent's is not used).
    """
    gl = getattr(_THREAD_GL, "context", None)
    if gl is None or _THREAD_GL.pid != os.getpid():
        if gl is not None:
            _FORKED_CONTEXTS.append(gl)
        gl = _THREAD_GL.context = mujoco.GLContext(1, 1)  # renders go to each MjrContext's offscreen buffer
        _THREAD_GL.pid = os.getpid()
    return gl


class SceneRenderer:
    """Renders a ``SimScene`` from many cameras with one ``MjrContext``.

    Use as a context manager (or call ``close``) so the GL resources are freed::

        with SceneRenderer(sim) as r:
            views = [r.render(cam) for cam in cameras]

    Args:
        scene: the compiled scene; its offscreen buffer (``build_spec(offscreen=)``)
            bounds the largest image that can be rendered.
        max_geom: capacity of the abstract scene.
        own_context: render in a GL context of its own (freed by ``close``) instead of the
            thread's shared one (``shared_gl_context``; ``close`` frees only this renderer's
            ``MjrContext``).
    """

    def __init__(self, scene: SimScene, max_geom: int = 10000, own_context: bool = False):
        self.scene = scene
        model = scene.model
        self.max_width = int(model.vis.global_.offwidth)
        self.max_height = int(model.vis.global_.offheight)
        self._own_gl = bool(own_context)
        self._gl = mujoco.GLContext(self.max_width, self.max_height) if self._own_gl else shared_gl_context()
        self._gl.make_current()
        self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        # The flat (segmentation) pass draws without multisampling; in a single-sample buffer of its
        # own it gives the same pixels without a multisampled buffer to fill and resolve (a third of
        # the pass). It draws no shadows, so its shadow map is the smallest.
        self._ctx_flat = self._ctx
        quality = model.vis.quality
        if quality.offsamples > 0:
            samples, shadow = int(quality.offsamples), int(quality.shadowsize)
            try:
                quality.offsamples, quality.shadowsize = 0, 16
                self._ctx_flat = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
            finally:
                quality.offsamples, quality.shadowsize = samples, shadow
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
        # Reversed z: the depth buffer reads 0 at the far plane, with far more precision.
        self._ctx.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._ctx_flat.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._scn = mujoco.MjvScene(model, maxgeom=max_geom)
        self._opt = mujoco.MjvOption()  # geom groups 0-2 visible: table, wall, visual meshes
        self._closed = False

    def __enter__(self) -> "SceneRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Frees the MuJoCo render context and the GL context (idempotent)."""
        if self._closed:
            return
        self._gl.make_current()
        if self._ctx_flat is not self._ctx:
            self._ctx_flat.free()
        self._ctx.free()
        if self._own_gl:
            self._gl.free()
        self._closed = True

    def __del__(self):
        try:
            self.close()
        except Exception:  # noqa: BLE001 — __del__ must not raise; at interpreter shutdown GL may already be gone
            pass

    def render(self, camera: Camera, data: mujoco.MjData | None = None,
               background: np.ndarray | None = None) -> RenderedScene:
        """Renders RGB, z-depth and segmentation from ``camera``.

        Args:
            camera: view with square pixels (``K[0,0] == K[1,1]``), at most the
                scene's offscreen buffer in size.
            data: simulation state to render (default ``scene.data``); call
                ``mj_forward`` after changing ``qpos``.
            background: ``(H, W, 3) uint8`` colours (top row first) to show where the colour
                pass draws no geometry, instead of the skybox (``_colour_over``); ``None``: the skybox.

        Returns:
            ``RenderedScene`` with depth 0 on background pixels.
        """
        rect, near, far = self._begin(camera, data)
        W, H = rect.width, rect.height
        if background is None:
            rgb = np.empty((H, W, 3), dtype=np.uint8)
            mujoco.mjr_render(rect, self._scn, self._ctx)
            mujoco.mjr_readPixels(rgb, None, rect, self._ctx)
            rgb = rgb[::-1]  # OpenGL rows start at the bottom of the image
        else:
            rgb = self._colour_over(rect, background)
        depth, seg = self._geometry_pass(rect, near, far)
        return RenderedScene(
            rgb=np.ascontiguousarray(rgb),
            depth=depth,
            seg=seg,
            camera=camera,
            object_ids=dict(self.scene.object_ids),
        )

    def _colour_over(self, rect: mujoco.MjrRect, background: np.ndarray) -> np.ndarray:
        """The colour pass without the skybox, laid over ``background`` by its coverage:
        ``(H, W, 3) uint8``, top row first.

        The skybox fills every pixel, multisampled, after the geometry: on the software rasteriser
        about a fifth of the time of a small view of one object. Without
        it the pass clears to black with alpha 0 and opaque geometry writes alpha 1, so the
        resolved alpha is each pixel's coverage and ``rgb + (1 - alpha) * background`` is the image
        the skybox would give over the same colours, to a level of rounding. Transparent surfaces
        blend their alpha as well: over them this is not what the skybox seen through them gives.
        """
        W, H = rect.width, rect.height
        if background.shape != (H, W, 3) or background.dtype != np.uint8:
            raise SimulationError(f"background must be ({H}, {W}, 3) uint8 for a {W}x{H} render, "
                                  f"got {background.shape} {background.dtype}")
        rgb = np.empty((H, W, 3), dtype=np.uint8)
        skybox = int(self._scn.flags[mujoco.mjtRndFlag.mjRND_SKYBOX])
        try:
            self._scn.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = 0
            mujoco.mjr_render(rect, self._scn, self._ctx)
            mujoco.mjr_readPixels(rgb, None, rect, self._ctx)
        finally:
            self._scn.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = skybox
        # mjr_readPixels resolved the multisampled buffer into the single-sample one: its alpha is the coverage.
        GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, self._ctx.offFBO_r if self._ctx.offSamples else self._ctx.offFBO)
        GL.glReadBuffer(GL.GL_COLOR_ATTACHMENT0)
        GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
        alpha = np.frombuffer(GL.glReadPixels(0, 0, W, H, GL.GL_ALPHA, GL.GL_UNSIGNED_BYTE), np.uint8).reshape(H, W)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
        # Empty pixels are black (the clear colour), so rgb + (1 - alpha) * background everywhere
        # (OpenCV: a tenth of NumPy's time); OpenGL rows start at the bottom of the image.
        clear = cv2.cvtColor(255 - alpha, cv2.COLOR_GRAY2RGB)
        out = cv2.add(rgb, cv2.multiply(cv2.flip(background, 0), clear, scale=1.0 / 255.0))
        return cv2.flip(out, 0)

    def render_geometry(self, camera: Camera, data: mujoco.MjData | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Z-depth ``(H, W)`` float32 [m] (0 off geometry) and segmentation ``(H, W)`` int32 alone.

        The second of ``render``'s two passes (the lit, multisampled colour pass is skipped:
        about a fifth of the cost), so depth and segmentation are those of ``render`` to the bit.
        """
        rect, near, far = self._begin(camera, data)
        return self._geometry_pass(rect, near, far)

    def _begin(self, camera: Camera, data: mujoco.MjData | None) -> tuple[mujoco.MjrRect, float, float]:
        """Checks ``camera``, updates the scene and sets the GL camera; returns the viewport and (near, far)."""
        if self._closed:
            raise SimulationError("render called after the renderer was closed")
        W, H = int(camera.width), int(camera.height)
        if W > self.max_width or H > self.max_height or W < 1 or H < 1:
            raise SimulationError(
                f"camera size {W}x{H} exceeds the scene's offscreen buffer "
                f"{self.max_width}x{self.max_height}; build the spec with a larger offscreen=(w, h)"
            )
        K = np.asarray(camera.K, dtype=float)
        if abs(K[0, 0] - K[1, 1]) > 1e-6 * K[0, 0] or abs(K[0, 1]) > 1e-9:
            # MuJoCo sets the frustum's left/right from the viewport aspect ratio.
            raise SimulationError(f"camera K must have square pixels and no skew, got fx={K[0, 0]}, fy={K[1, 1]}")
        data = self.scene.data if data is None else data
        self._gl.make_current()
        if not self._own_gl:
            # Another renderer in the shared context may have bound its own framebuffer.
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
        mujoco.mjv_updateScene(
            self.scene.model, data, self._opt, None, _free_camera_like(camera.T_wc), mujoco.mjtCatBit.mjCAT_ALL,
            self._scn
        )
        near, far = self._set_gl_camera(camera.T_wc, K, W, H)
        return mujoco.MjrRect(0, 0, W, H), near, far

    def _geometry_pass(self, rect: mujoco.MjrRect, near: float, far: float) -> tuple[np.ndarray, np.ndarray]:
        """The flat segmentation pass: ``(depth, seg)``, top row first."""
        W, H = rect.width, rect.height
        flags = self._scn.flags.copy()
        try:
            self._scn.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = True
            self._scn.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = True
            # Depth is read from this pass: segment rendering turns multisampling off,
            # so depth is sampled at pixel centres (the multisampled colour pass
            # resolves depth from one sub-pixel sample, ~0.4 px off centre) and it
            # agrees pixel for pixel with the segmentation.
            idrgb = np.empty((H, W, 3), dtype=np.uint8)
            zbuf = np.empty((H, W), dtype=np.float32)
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx_flat)
            mujoco.mjr_render(rect, self._scn, self._ctx_flat)
            mujoco.mjr_readPixels(idrgb, zbuf, rect, self._ctx_flat)
        finally:
            np.copyto(self._scn.flags, flags)
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)

        seg = self._decode_segmentation(idrgb)
        depth = _linear_depth(zbuf, near, far)
        # Background (and the odd edge pixel whose depth sample missed the geometry)
        # reads the far plane; it carries no measurement, so it becomes 0.
        depth[(seg == 0) | (depth >= 0.999 * far)] = 0.0
        # OpenGL rows start at the bottom of the image.
        return np.ascontiguousarray(depth[::-1]), np.ascontiguousarray(seg[::-1])

    def _set_gl_camera(self, T_wc: np.ndarray, K: np.ndarray, W: int, H: int) -> tuple[float, float]:
        """Writes the exact view into both eyes of the ``mjvGLCamera``; returns (near, far) [m]."""
        R_w_mj = T_wc[:3, :3] @ R_MJ_FROM_CV.T  # MuJoCo camera axes in the world
        pos = T_wc[:3, 3]
        forward, up = -R_w_mj[:, 2], R_w_mj[:, 1]
        f, cx, cy = K[0, 0], K[0, 2], K[1, 2]
        near = float(self._scn.camera[0].frustum_near)
        far = float(self._scn.camera[0].frustum_far)
        for gl in self._scn.camera[:2]:
            gl.pos[:] = pos
            gl.forward[:] = forward
            gl.up[:] = up
            gl.orthographic = 0
            # Frustum at the near plane in OpenGL camera coordinates (y up): image
            # row v = 0 is the top edge, column u = W/2 offsets the centre.
            gl.frustum_top = near * cy / f
            gl.frustum_bottom = -near * (H - cy) / f
            gl.frustum_center = near * (W / 2.0 - cx) / f
            gl.frustum_width = 0.0  # 0: MuJoCo derives left/right from the viewport aspect
        return near, far

    def _decode_segmentation(self, idrgb: np.ndarray) -> np.ndarray:
        """Maps MuJoCo's segment colours (scene geom index + 1) to segmentation ids."""
        code = idrgb[..., 0].astype(np.int64) | (idrgb[..., 1].astype(np.int64) << 8) | (
            idrgb[..., 2].astype(np.int64) << 16
        )
        n = self._scn.ngeom
        lut = np.zeros(n + 1, dtype=np.int32)  # code 0: nothing drawn
        geom_ids = self.scene.geom_object_id
        for g in self._scn.geoms[:n]:
            if g.segid >= 0 and g.objtype == mujoco.mjtObj.mjOBJ_GEOM and 0 <= g.objid < len(geom_ids):
                lut[g.segid + 1] = geom_ids[g.objid]
        if code.max(initial=0) > n:
            raise SimulationError("segmentation decoding failed: colour codes beyond the scene's geoms")
        return lut[code]


def _linear_depth(zbuf: np.ndarray, near: float, far: float) -> np.ndarray:
    """Reversed-z depth buffer (1 at ``near``, 0 at ``far``) to z-depth [m], ``float32``."""
    # glFrustum maps z_eye to NDC z = (A z_eye + B) / -z_eye; MuJoCo's reversed-z
    # window depth is d = -0.5 * z_ndc + 0.5, so z = B' / (d + A') with
    # A' = -0.5 A - 0.5 and B' = -0.5 B.
    zf, zn = np.float32(far), np.float32(near)
    a = -(zf + zn) / (zf - zn)
    b = -(np.float32(2) * zf * zn) / (zf - zn)
    a2, b2 = -0.5 * float(a) - 0.5, -0.5 * float(b)
    return (b2 / (zbuf.astype(np.float64) + a2)).astype(np.float32)


def render_scene(scene: SimScene, camera: Camera) -> RenderedScene:
    """Renders one view with a renderer that is opened and closed here."""
    with SceneRenderer(scene) as r:
        return r.render(camera)

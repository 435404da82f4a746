import numpy as np

from imengine_core.perception.hand_mask import HandMaskConfig, hand_mask, in_front_mask


def _wood_and_dark_patch(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A wood-toned ``s0``, and an edit with a darker patch of the same chromaticity: dark skin
    over the table, or the table in shadow; pixels alone cannot tell them apart."""
    wood = np.array([178.0, 128.0, 90.0])
    s0 = np.clip(wood + rng.normal(0, 3, (120, 160, 3)), 0, 255).astype(np.uint8)
    edited = s0.copy()
    edited[40:80, 50:110] = np.clip(0.7 * s0[40:80, 50:110].astype(float), 0, 255).astype(np.uint8)
    patch = np.zeros((120, 160), bool)
    patch[40:80, 50:110] = True
    return s0, edited, patch


def test_a_dark_patch_is_a_shadow_unless_it_lies_in_front_of_the_scene():
    s0, edited, patch = _wood_and_dark_patch(np.random.default_rng(0))
    assert not hand_mask(edited, s0).any()  # same chromaticity, only darker: a shadow
    m = hand_mask(edited, s0, in_front=patch)
    iou = (m & patch).sum() / (m | patch).sum()
    assert iou > 0.9, iou


def test_in_front_mask_needs_a_margin_and_a_rendered_surface():
    rendered = np.full((4, 4), 1.0)
    rendered[0, 0] = 0.0  # background: nothing rendered there
    depth = np.full((4, 4), 0.97)
    depth[1, 1] = 0.90
    depth[0, 0] = 0.5
    depth[2, 2] = np.nan
    m = in_front_mask(depth, rendered, HandMaskConfig(front_tol=0.05))
    assert m.sum() == 1 and m[1, 1]  # 3 cm nearer is the depth model's error; 10 cm is in front

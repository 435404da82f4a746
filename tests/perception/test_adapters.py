"""Real-model adapters load tiny randomly initialised models saved locally (offline)."""

import os

import numpy as np
import pytest

os.environ["HF_HUB_OFFLINE"] = "1"
transformers = pytest.importorskip("transformers")


def test_depth_anything_adapter(tmp_path):
    from transformers import DepthAnythingConfig, DepthAnythingForDepthEstimation, Dinov2Config, DPTImageProcessor

    from imengine_core.backends import make_depth_estimator
    from imengine_core.perception.depth import DepthConfig

    bb = Dinov2Config(hidden_size=32, num_hidden_layers=2, num_attention_heads=2, intermediate_size=64,
                      image_size=56, patch_size=14, out_indices=[1, 2], out_features=["stage1", "stage2"],
                      reshape_hidden_states=False)
    cfg = DepthAnythingConfig(backbone_config=bb, neck_hidden_sizes=[16, 32], reassemble_factors=[2, 1],
                              fusion_hidden_size=16, head_hidden_size=8, reassemble_hidden_size=32)
    DepthAnythingForDepthEstimation(cfg).save_pretrained(tmp_path)
    DPTImageProcessor(size={"height": 56, "width": 56}, keep_aspect_ratio=False, ensure_multiple_of=14,
                      do_pad=False).save_pretrained(tmp_path)
    est = make_depth_estimator(DepthConfig(backend="depth_anything", model_path=str(tmp_path)))
    img = np.random.default_rng(0).integers(0, 255, (60, 80, 3), dtype=np.uint8)
    d = est.estimate(img)
    assert d.shape == (60, 80) and d.dtype == np.float32 and np.isfinite(d).all()


def test_sam_adapter(tmp_path):
    from transformers import SamConfig, SamImageProcessor, SamModel, SamProcessor

    from imengine_core.perception.segmentation import SamSegmenter

    cfg = SamConfig(
        vision_config=dict(hidden_size=32, num_hidden_layers=2, num_attention_heads=2, mlp_dim=64, image_size=64,
                           patch_size=16, output_channels=16, window_size=2, global_attn_indexes=[1], num_pos_feats=8),
        prompt_encoder_config=dict(hidden_size=16, image_size=64, patch_size=16, mask_input_channels=4),
        mask_decoder_config=dict(hidden_size=16, num_hidden_layers=2, num_attention_heads=2, mlp_dim=32,
                                 iou_head_hidden_dim=16),
    )
    SamModel(cfg).save_pretrained(tmp_path)
    processor = SamProcessor(SamImageProcessor(size={"longest_edge": 64}, pad_size={"height": 64, "width": 64}))
    processor.save_pretrained(tmp_path)
    seg = SamSegmenter(tmp_path)
    img = np.random.default_rng(0).integers(0, 255, (48, 64, 3), dtype=np.uint8)
    m = seg.segment(img, (10, 10, 40, 30))
    assert m.shape == (48, 64) and m.dtype == bool


def test_dino_provider(tmp_path):
    from transformers import Dinov2Config, Dinov2Model

    from imengine_core.perception.pose import DinoProvider, GoalView, Template

    Dinov2Model(Dinov2Config(hidden_size=32, num_hidden_layers=2, num_attention_heads=2, intermediate_size=64,
                             image_size=56, patch_size=14)).save_pretrained(tmp_path)
    prov = DinoProvider(tmp_path, side=56)
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (56, 56, 3), dtype=np.uint8)
    mask = np.ones((56, 56), bool)
    prov.prepare(GoalView(img, np.ones((56, 56)), mask, np.eye(3), np.eye(4), np.zeros((0, 3))))
    tpl = Template(np.eye(3), np.eye(4), img.copy(), np.ones((56, 56), np.float32), mask, np.eye(3))
    uv_t, uv_g = prov.match(tpl, None)
    # Identical images: mutual nearest neighbours are the same patches.
    assert len(uv_t) > 0 and np.allclose(uv_t, uv_g)

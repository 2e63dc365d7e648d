"""Pretrained backbones through transformers, from local folders: tiny random configs written offline."""

import pytest
import torch

transformers = pytest.importorskip("transformers")

from vla.backbones import BackboneError  # noqa: E402
from vla.checkpoint import load_model, save_checkpoint  # noqa: E402
from vla.config import get_config  # noqa: E402
from vla.model import VLAModel  # noqa: E402


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    root = tmp_path_factory.mktemp("backbones")
    torch.manual_seed(0)
    siglip = transformers.SiglipVisionModel(transformers.SiglipVisionConfig(
        hidden_size=32, intermediate_size=64, num_hidden_layers=1, num_attention_heads=2, image_size=32,
        patch_size=8))
    siglip.save_pretrained(root / "siglip")
    vit = transformers.ViTModel(transformers.ViTConfig(
        hidden_size=32, intermediate_size=64, num_hidden_layers=1, num_attention_heads=2, image_size=32,
        patch_size=16, num_channels=1), add_pooling_layer=False)
    vit.save_pretrained(root / "usfm")
    gemma = transformers.GemmaModel(transformers.GemmaConfig(
        vocab_size=64, hidden_size=32, intermediate_size=64, num_hidden_layers=2, num_attention_heads=2,
        num_key_value_heads=1, head_dim=16))
    gemma.save_pretrained(root / "gemma")
    return root


def test_preset_with_siglip_usfm_and_gemma_backbones(folders, batch, tmp_path):
    config = get_config("forceu-vla-tiny", vision_backbone=str(folders / "siglip"),
                        us_backbone=str(folders / "usfm"), vlm_backbone=str(folders / "gemma"))
    torch.manual_seed(0)
    model = VLAModel(config)
    assert model.prefix_pos.shape[1] == config.prompt_len + 2 * 16  # SigLIP 32 px / 8 px patches -> 16 tokens
    assert model.trunk.n_layers == 2
    us_weight = model.us_encoder.backbone.embeddings.patch_embeddings.projection.weight
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-3)
    for step in range(2):
        optimizer.zero_grad()
        loss, _ = model.compute_loss(batch, generator=torch.Generator().manual_seed(step))
        loss.backward()
        assert model.vision.backbone.embeddings.patch_embedding.weight.grad.abs().sum() > 0
        # FUSFM's zero-initialised output projections block the ultrasound gradient until their first update
        assert (us_weight.grad.abs().sum() > 0) == (step == 1)
        optimizer.step()
    noise = torch.randn(4, 10, 6, generator=torch.Generator().manual_seed(1))
    model.eval()
    actions = model.sample_actions(batch, noise=noise)
    assert actions.shape == (4, 10, 6) and torch.isfinite(actions).all()
    loaded = load_model(save_checkpoint(tmp_path / "ckpt", model))
    assert torch.equal(loaded.sample_actions(batch, noise=noise), actions)


def test_backbone_errors(folders, tmp_path):
    with pytest.raises(BackboneError, match="no config.json"):
        VLAModel(get_config("pi0-tiny", vision_backbone=str(tmp_path / "missing")))
    with pytest.raises(BackboneError, match="hidden size 32 but the config's width is 64"):
        VLAModel(get_config("pi0-tiny", width=64, expert_width=64, vlm_backbone=str(folders / "gemma")))

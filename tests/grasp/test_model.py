import pytest
import torch

from graspfill.errors import ModelError
from graspfill.grasp.model import (
    CBAM,
    PRESETS,
    GraspNet,
    ModelConfig,
    SimAM,
    build_model,
    count_macs,
    fuse_for_inference,
    parameter_count,
)


@pytest.mark.parametrize("name", list(PRESETS))
@pytest.mark.parametrize("in_channels", [1, 3, 4])
def test_presets_give_four_maps_at_input_resolution(name: str, in_channels: int) -> None:
    model = build_model(name, in_channels=in_channels, channels=8).eval()
    with torch.no_grad():
        out = model(torch.randn(2, in_channels, 64, 64))
    assert out.shape == (2, 4, 64, 64)
    assert torch.isfinite(out).all()


def test_any_input_side_keeps_its_resolution() -> None:
    model = build_model("simam-grcnn", channels=8).eval()
    with torch.no_grad():
        assert model(torch.randn(1, 4, 70, 66)).shape == (1, 4, 70, 66)


def test_presets_place_attention_and_mish_as_the_paper_says() -> None:
    simam = build_model("simam-grcnn", channels=8)
    assert isinstance(simam.attention_in, SimAM) and isinstance(simam.attention_out, SimAM)
    assert isinstance(simam.encoder[0][2], torch.nn.Mish)
    assert all(isinstance(block[2], torch.nn.ReLU) for block in simam.encoder[1:])
    cbam = build_model("cbam-grcnn", channels=8)
    assert isinstance(cbam.attention_in, CBAM) and isinstance(cbam.attention_out, CBAM)
    plain = build_model("grcnn", channels=8)
    assert isinstance(plain.attention_in, torch.nn.Identity) and isinstance(plain.encoder[0][2], torch.nn.ReLU)


def test_simam_adds_no_parameters_and_cbam_does() -> None:
    assert parameter_count(SimAM()) == 0
    plain, simam, cbam = (parameter_count(build_model(n)) for n in ("grcnn", "simam-grcnn", "cbam-grcnn"))
    assert simam == plain
    assert cbam > plain
    assert 1.85e6 < plain < 1.95e6  # the paper's ~1.9 M at width 32


def test_simam_reweights_features() -> None:
    x = torch.randn(2, 3, 8, 8)
    y = SimAM()(x)
    assert y.shape == x.shape
    ratio = y / x
    assert (ratio > 0.5).all() and (ratio < 1.0).all()  # sigmoid of an energy >= 0.5
    assert not torch.allclose(ratio, ratio.flatten()[0].expand_as(ratio))  # outliers get more weight


def test_bad_settings_are_model_errors() -> None:
    with pytest.raises(ModelError, match="unknown architecture"):
        build_model("resnet")
    with pytest.raises(ModelError, match="in_channels"):
        build_model("grcnn", in_channels=2)
    with pytest.raises(ModelError, match="unknown model settings"):
        ModelConfig.from_dict({"arch": "grcnn", "colour": 1})


def test_mac_count_scales_with_the_image_area() -> None:
    model = GraspNet(ModelConfig.preset("grcnn", channels=8))
    small, large = count_macs(model, 32), count_macs(model, 64)
    assert small > 0 and large == pytest.approx(4 * small, rel=0.01)


@pytest.mark.parametrize("name", list(PRESETS))
def test_fused_inference_copy_gives_the_same_maps(name: str) -> None:
    torch.manual_seed(1)
    model = build_model(name, channels=8)
    model.train()
    with torch.no_grad():
        model(torch.randn(4, 4, 48, 48) * 2 + 0.5)  # move the batch-norm statistics away from identity
    model.eval()
    fused = fuse_for_inference(model)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in fused.modules())
    x = torch.randn(2, 4, 48, 48)
    with torch.no_grad():
        assert torch.allclose(fused(x), model(x), atol=1e-4)
    assert any(isinstance(m, torch.nn.BatchNorm2d) for m in model.modules())  # the original is untouched

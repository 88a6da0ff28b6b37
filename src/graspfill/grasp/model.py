"""The GR-ConvNet family: plain GRCNN, CBAM-GRCNN and the paper's SimAM-GRCNN.

Encoder: a 9x9 conv at full resolution, two stride-2 4x4 convs (the "first conv stack"), five residual blocks;
decoder: two stride-2 4x4 transposed convs back to full resolution, a 9x9 conv, and four 1x1 heads with dropout
(quality, cos 2θ, sin 2θ, width). Attention (SimAM or CBAM) sits after the first conv stack and after the
residual stack; `activation="mish"` replaces ReLU in the first conv block only (the paper's CBA1).

The stride-1 9x9 layer of the decoder is an ordinary Conv2d (the reference uses a ConvTranspose2d, which is the
same operator family but slow in ONNX Runtime), and any input side is accepted: it is padded to a multiple of 4
and the outputs are cropped back, so the four maps always have the input's resolution.
"""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass, fields
from typing import Any

from graspfill import _runtime

_runtime.configure()

import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402
from torch import nn  # noqa: E402

from graspfill.errors import ModelError  # noqa: E402

ATTENTIONS = ("none", "simam", "cbam")
ACTIVATIONS = ("relu", "mish")
PRESETS: dict[str, dict[str, str]] = {
    "grcnn": {"attention": "none", "activation": "relu"},
    "cbam-grcnn": {"attention": "cbam", "activation": "relu"},
    "simam-grcnn": {"attention": "simam", "activation": "mish"},
}


@dataclass(frozen=True)
class ModelConfig:
    """Everything needed to rebuild a network (saved as JSON next to its state_dict)."""

    arch: str = "simam-grcnn"
    in_channels: int = 4
    channels: int = 32
    dropout: float = 0.1
    attention: str = "simam"
    activation: str = "mish"
    input_size: int = 224
    px_per_diameter: float | None = None
    """Scale-aware input (`graspfill.grasp.preprocess`, "The scale rule"): a cartridge's diameter spans this many
    input pixels. None (every model trained before it): the centred square, as always. Not a network setting, but
    the network was trained on it, so it travels with the weights."""

    def __post_init__(self) -> None:
        if self.in_channels not in (1, 3, 4):
            raise ModelError(f"in_channels must be 1, 3 or 4, got {self.in_channels}")
        if self.attention not in ATTENTIONS:
            raise ModelError(f"attention must be one of {ATTENTIONS}, got {self.attention!r}")
        if self.activation not in ACTIVATIONS:
            raise ModelError(f"activation must be one of {ACTIVATIONS}, got {self.activation!r}")
        if self.channels < 1 or not 0.0 <= self.dropout < 1.0 or self.input_size < 8:
            raise ModelError(
                f"bad model size: channels={self.channels}, dropout={self.dropout}, input_size={self.input_size}"
            )
        p = self.px_per_diameter
        if p is not None and not (isinstance(p, int | float) and math.isfinite(p) and 1.0 <= p <= 1000.0):
            raise ModelError(f"px_per_diameter must be a number of input pixels in [1, 1000], got {p!r}")

    @classmethod
    def preset(cls, name: str, **overrides: Any) -> ModelConfig:
        if name not in PRESETS:
            raise ModelError(f"unknown architecture {name!r}; choose one of {', '.join(PRESETS)}")
        return cls(arch=name, **{**PRESETS[name], **overrides})

    def to_dict(self) -> dict[str, Any]:
        """Plain data; `px_per_diameter` only when set, so a model that is not scale-aware writes what it always did."""
        data = asdict(self)
        if data["px_per_diameter"] is None:
            del data["px_per_diameter"]
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "config") -> ModelConfig:
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ModelError(f"{source}: unknown model settings {sorted(unknown)}")
        try:
            return cls(**data)
        except TypeError as exc:
            raise ModelError(f"{source}: {exc}") from exc


class SimAM(nn.Module):
    """Parameter-free 3-D attention (Yang et al., 2021): weights from the closed-form minimal neuron energy."""

    def __init__(self, e_lambda: float = 1e-4) -> None:
        super().__init__()
        self.e_lambda = e_lambda

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        n = x.shape[2] * x.shape[3] - 1
        d = (x - x.mean(dim=(2, 3), keepdim=True)).pow(2)
        energy_inv = d / (4 * (d.sum(dim=(2, 3), keepdim=True) / max(n, 1) + self.e_lambda)) + 0.5
        return x * torch.sigmoid(energy_inv)


class CBAM(nn.Module):
    """Convolutional block attention (Woo et al., 2018): channel attention, then spatial attention."""

    def __init__(self, channels: int, reduction: int = 16, kernel_size: int = 7) -> None:
        super().__init__()
        hidden = max(1, channels // reduction)
        self.mlp = nn.Sequential(
            nn.Conv2d(channels, hidden, 1, bias=False),
            nn.ReLU(inplace=True),
            nn.Conv2d(hidden, channels, 1, bias=False),
        )
        self.spatial = nn.Conv2d(2, 1, kernel_size, padding=kernel_size // 2, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        channel = torch.sigmoid(self.mlp(F.adaptive_avg_pool2d(x, 1)) + self.mlp(F.adaptive_max_pool2d(x, 1)))
        x = x * channel
        pooled = torch.cat([x.mean(dim=1, keepdim=True), x.amax(dim=1, keepdim=True)], dim=1)
        return x * torch.sigmoid(self.spatial(pooled))


class ResidualBlock(nn.Module):
    def __init__(self, channels: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(channels, channels, 3, padding=1)
        self.bn1 = nn.BatchNorm2d(channels)
        self.conv2 = nn.Conv2d(channels, channels, 3, padding=1)
        self.bn2 = nn.BatchNorm2d(channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = F.relu(self.bn1(self.conv1(x)))
        return x + self.bn2(self.conv2(y))


def _attention(kind: str, channels: int) -> nn.Module:
    if kind == "simam":
        return SimAM()
    if kind == "cbam":
        return CBAM(channels)
    return nn.Identity()


def _cba(conv: nn.Module, channels: int, activation: nn.Module) -> nn.Sequential:
    return nn.Sequential(conv, nn.BatchNorm2d(channels), activation)


class GraspNet(nn.Module):
    """GR-ConvNet with optional attention. Input (B, C, H, W); output (B, 4, H, W): Q, cos 2θ, sin 2θ, width."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        c = config.channels
        first_activation = nn.Mish() if config.activation == "mish" else nn.ReLU(inplace=True)
        self.encoder = nn.Sequential(
            _cba(nn.Conv2d(config.in_channels, c, 9, padding=4), c, first_activation),
            _cba(nn.Conv2d(c, 2 * c, 4, stride=2, padding=1), 2 * c, nn.ReLU(inplace=True)),
            _cba(nn.Conv2d(2 * c, 4 * c, 4, stride=2, padding=1), 4 * c, nn.ReLU(inplace=True)),
        )
        self.attention_in = _attention(config.attention, 4 * c)
        self.residuals = nn.Sequential(*[ResidualBlock(4 * c) for _ in range(5)])
        self.attention_out = _attention(config.attention, 4 * c)
        self.decoder = nn.Sequential(
            _cba(nn.ConvTranspose2d(4 * c, 2 * c, 4, stride=2, padding=1), 2 * c, nn.ReLU(inplace=True)),
            _cba(nn.ConvTranspose2d(2 * c, c, 4, stride=2, padding=1), c, nn.ReLU(inplace=True)),
            nn.Conv2d(c, c, 9, padding=4),
        )
        self.dropout = nn.Dropout(config.dropout)
        self.heads = nn.ModuleList([nn.Conv2d(c, 1, 1) for _ in range(4)])
        for module in self.modules():
            if isinstance(module, nn.Conv2d | nn.ConvTranspose2d):
                nn.init.xavier_uniform_(module.weight, gain=1.0)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        height, width = x.shape[-2:]
        pad_h, pad_w = (-height) % 4, (-width) % 4
        if pad_h or pad_w:
            x = F.pad(x, (0, pad_w, 0, pad_h), mode="replicate")
        features = self.attention_in(self.encoder(x))
        features = self.attention_out(self.residuals(features))
        features = self.decoder(features)  # no ReLU after the last conv: one here can die and freeze all maps
        features = self.dropout(features)
        out = torch.cat([head(features) for head in self.heads], dim=1)
        return out[..., :height, :width]


def build_model(
    name: str, in_channels: int = 4, channels: int = 32, dropout: float = 0.1, input_size: int = 224, **overrides: Any
) -> GraspNet:
    """One of the presets `grcnn`, `cbam-grcnn`, `simam-grcnn` (attention/activation can be overridden)."""
    config = ModelConfig.preset(
        name, in_channels=in_channels, channels=channels, dropout=dropout, input_size=input_size, **overrides
    )
    return GraspNet(config)


def fuse_for_inference(model: GraspNet) -> GraspNet:
    """A copy of `model` in eval mode with every BatchNorm folded into the convolution before it (same outputs
    up to float rounding, fewer passes over memory: the fast path for live inference)."""
    from torch.nn.utils.fusion import fuse_conv_bn_eval

    fused = copy.deepcopy(model).eval()
    for block in [*fused.encoder, *fused.decoder]:
        if isinstance(block, nn.Sequential) and isinstance(block[1], nn.BatchNorm2d):
            block[0] = fuse_conv_bn_eval(block[0], block[1], transpose=isinstance(block[0], nn.ConvTranspose2d))
            block[1] = nn.Identity()
    for res in fused.residuals:
        assert isinstance(res, ResidualBlock)
        res.conv1, res.bn1 = fuse_conv_bn_eval(res.conv1, res.bn1), nn.Identity()
        res.conv2, res.bn2 = fuse_conv_bn_eval(res.conv2, res.bn2), nn.Identity()
    return fused


def parameter_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def count_macs(model: nn.Module, input_size: int) -> int:
    """Multiply-accumulates of one forward pass at batch 1 (FLOPs from torch's counter, halved)."""
    from torch.utils.flop_counter import FlopCounterMode

    in_channels = model.config.in_channels if isinstance(model, GraspNet) else 4
    was_training = model.training
    model.eval()
    counter = FlopCounterMode(display=False)
    with torch.no_grad(), counter:
        model(torch.zeros(1, in_channels, input_size, input_size))
    model.train(was_training)
    return counter.get_total_flops() // 2

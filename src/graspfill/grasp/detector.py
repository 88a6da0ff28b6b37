"""Live grasp detection: `GrcnnGraspDetector` implements `graspfill.interfaces.GraspDetector`.

A frame (for example 640x480) is centre-cropped to its largest square, resized to the network's input size and
normalised by the same functions training used (`graspfill.grasp.preprocess`); the detected grasps are mapped
back to full-frame pixel coordinates (centre and width), angle in (-pi/2, pi/2], best first.
"""

from __future__ import annotations

from pathlib import Path

from graspfill import _runtime

_runtime.configure()

import numpy as np  # noqa: E402
import torch  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from graspfill.grasp.checkpoint import load_model  # noqa: E402
from graspfill.grasp.model import GraspNet, ModelConfig, fuse_for_inference  # noqa: E402
from graspfill.grasp.postprocess import PostprocessSettings, grasps_from_maps  # noqa: E402
from graspfill.grasp.preprocess import View, network_input, prepare_view  # noqa: E402
from graspfill.interfaces import ImageGrasp, RGBDFrame, validate_rgbd  # noqa: E402


def image_grasps(maps: NDArray[np.float32], view: View, settings: PostprocessSettings) -> list[ImageGrasp]:
    """Ranked grasps of output maps, mapped from network-input pixels back to the full image (any backend)."""
    grasps = []
    for g in grasps_from_maps(maps, settings):
        x, y, width = view.to_image(g.x, g.y, g.width)
        grasps.append(ImageGrasp(x=x, y=y, angle=g.angle, width=width, quality=g.quality, length=g.length / view.scale))
    return grasps


class GrcnnGraspDetector:
    """A GR-ConvNet-family network behind the `GraspDetector` protocol."""

    def __init__(
        self,
        model: GraspNet,
        config: ModelConfig,
        settings: PostprocessSettings | None = None,
        device: str | torch.device = "cpu",
        source: str = "",
    ) -> None:
        _runtime.configure_torch()
        self.config = config
        self.settings = settings or PostprocessSettings()
        self.device = torch.device(device)
        # BatchNorm folded into the convolutions: same maps within 1e-5, faster (benchmarks/grasp_speed.py).
        net = fuse_for_inference(model) if isinstance(model, GraspNet) else model.eval()
        self.model = net.to(self.device).to(memory_format=torch.channels_last)
        self.source = source

    @classmethod
    def from_path(
        cls, path: Path | str, settings: PostprocessSettings | None = None, device: str = "cpu"
    ) -> GrcnnGraspDetector:
        """From a run folder, a checkpoint `.pt` or a shipped `models/<name>/` folder (ModelError if unusable)."""
        model, config = load_model(path)
        return cls(model, config, settings=settings, device=device, source=str(path))

    def predict_maps(self, rgb: NDArray[np.uint8], depth: NDArray[np.floating]) -> tuple[NDArray[np.float32], View]:
        """Raw (4, S, S) output maps for an RGB-D pair of any shape, and the view that maps them to the image."""
        rgb_in, depth_in, view = prepare_view(rgb, depth, self.config.input_size)
        x = torch.from_numpy(network_input(rgb_in, depth_in, self.config.in_channels))[None].to(self.device)
        with torch.inference_mode():
            maps = self.model(x.contiguous(memory_format=torch.channels_last))[0].float().cpu().numpy()
        return maps, view

    def detect(self, rgb: NDArray[np.uint8], depth: NDArray[np.floating]) -> list[ImageGrasp]:
        """Grasps in full-image pixels, best first."""
        validate_rgbd(rgb, depth)
        maps, view = self.predict_maps(rgb, depth)
        return image_grasps(maps, view, self.settings)

    def detect_grasps(self, frame: RGBDFrame) -> list[ImageGrasp]:
        return self.detect(frame.rgb, frame.depth)

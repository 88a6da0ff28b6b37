"""Live grasp detection: `GrcnnGraspDetector` implements `graspfill.interfaces.GraspDetector`.

A frame (for example 640x480) is cut into the network's views by the function training and evaluation use
(`graspfill.grasp.preprocess.prepare_views`): its largest centred square resized to the input size, or, for a
scale-aware model (`px_per_diameter` in its model.json), square tiles sized from the frame's depth, its
intrinsics and the cell's cartridge diameters (given when the detector is built). Each view is normalised as in
training, the views run as one batch, and the grasps are mapped back to full-frame pixel coordinates (centre and
width) and merged (`postprocess.grasps_in_image`), angle in (-pi/2, pi/2], best first.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from graspfill import _runtime

_runtime.configure()

import numpy as np  # noqa: E402
import torch  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from graspfill.errors import InputError  # noqa: E402
from graspfill.frames import Intrinsics  # noqa: E402
from graspfill.grasp.checkpoint import load_model  # noqa: E402
from graspfill.grasp.model import GraspNet, ModelConfig, fuse_for_inference  # noqa: E402
from graspfill.grasp.postprocess import PostprocessSettings, grasps_in_image  # noqa: E402
from graspfill.grasp.preprocess import ScaleContext, View, network_input, prepare_views  # noqa: E402
from graspfill.interfaces import ImageGrasp, RGBDFrame, validate_rgbd  # noqa: E402


def image_grasps(maps: NDArray[np.float32], view: View, settings: PostprocessSettings) -> list[ImageGrasp]:
    """Ranked grasps of one view's output maps, mapped from network-input pixels back to the full image."""
    return grasps_in_image([maps], [view], settings)


def scale_context(
    config: ModelConfig, diameters_m: Sequence[float], intrinsics: Intrinsics | None
) -> ScaleContext | None:
    """What `prepare_views` needs for a scale-aware model (None for any other, which needs nothing)."""
    if config.px_per_diameter is None:
        return None
    if intrinsics is None:
        raise InputError("a scale-aware grasp model needs the frame's intrinsics (call detect_grasps with a frame)")
    return ScaleContext(intrinsics, tuple(diameters_m))


def check_diameters(config: ModelConfig, diameters_m: Sequence[float], source: str) -> tuple[float, ...]:
    """The cell's cartridge diameters, refused up front when a scale-aware model has none to work with."""
    diameters = tuple(float(d) for d in diameters_m)
    if config.px_per_diameter is not None:
        if not diameters:
            raise InputError(
                f"{source or 'grasp model'} is scale-aware (px_per_diameter={config.px_per_diameter:g}): give the "
                "cell's cartridge diameters (cartridge_diameters_m / --cartridge-diameter-mm)"
            )
        ScaleContext(Intrinsics(1.0, 1.0, 0.0, 0.0, 1, 1), diameters)  # checks each diameter
    return diameters


class GrcnnGraspDetector:
    """A GR-ConvNet-family network behind the `GraspDetector` protocol."""

    def __init__(
        self,
        model: GraspNet,
        config: ModelConfig,
        settings: PostprocessSettings | None = None,
        device: str | torch.device = "cpu",
        source: str = "",
        cartridge_diameters_m: Sequence[float] = (),
    ) -> None:
        """`cartridge_diameters_m`: the cell's cartridge kinds (metres); needed by a scale-aware model only."""
        _runtime.configure_torch()
        self.config = config
        self.settings = settings or PostprocessSettings()
        self.device = torch.device(device)
        self.cartridge_diameters_m = check_diameters(config, cartridge_diameters_m, source)
        # BatchNorm folded into the convolutions: same maps within 1e-5, faster (benchmarks/grasp_speed.py).
        net = fuse_for_inference(model) if isinstance(model, GraspNet) else model.eval()
        self.model = net.to(self.device).to(memory_format=torch.channels_last)
        self.source = source

    @classmethod
    def from_path(
        cls,
        path: Path | str,
        settings: PostprocessSettings | None = None,
        device: str = "cpu",
        cartridge_diameters_m: Sequence[float] = (),
    ) -> GrcnnGraspDetector:
        """From a run folder, a checkpoint `.pt` or a shipped `models/<name>/` folder (ModelError if unusable)."""
        model, config = load_model(path)
        return cls(
            model,
            config,
            settings=settings,
            device=device,
            source=str(path),
            cartridge_diameters_m=cartridge_diameters_m,
        )

    def predict_all(
        self, rgb: NDArray[np.uint8], depth: NDArray[np.floating], intrinsics: Intrinsics | None = None
    ) -> tuple[list[NDArray[np.float32]], list[View]]:
        """Raw (4, S, S) output maps of every view of an RGB-D pair, and the views that map them to the image."""
        context = scale_context(self.config, self.cartridge_diameters_m, intrinsics)
        prepared = prepare_views(rgb, depth, self.config.input_size, self.config.px_per_diameter, context)
        x = np.stack([network_input(r, d, self.config.in_channels) for r, d, _ in prepared])
        batch = torch.from_numpy(x).to(self.device)
        with torch.inference_mode():
            maps = self.model(batch.contiguous(memory_format=torch.channels_last)).float().cpu().numpy()
        return list(maps), [view for _, _, view in prepared]

    def predict_maps(self, rgb: NDArray[np.uint8], depth: NDArray[np.floating]) -> tuple[NDArray[np.float32], View]:
        """Raw (4, S, S) output maps for an RGB-D pair of any shape, and the view that maps them to the image
        (a model that is not scale-aware: its only view)."""
        maps, views = self.predict_all(rgb, depth)
        return maps[0], views[0]

    def detect(
        self, rgb: NDArray[np.uint8], depth: NDArray[np.floating], intrinsics: Intrinsics | None = None
    ) -> list[ImageGrasp]:
        """Grasps in full-image pixels, best first (`intrinsics`: needed by a scale-aware model only)."""
        validate_rgbd(rgb, depth, intrinsics)
        maps, views = self.predict_all(rgb, depth, intrinsics)
        return grasps_in_image(maps, views, self.settings)

    def detect_grasps(self, frame: RGBDFrame) -> list[ImageGrasp]:
        return self.detect(frame.rgb, frame.depth, frame.intrinsics)

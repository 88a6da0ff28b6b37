"""The scale-aware input (`preprocess.prepare_views`): the crop rule, the tiles, the round trip from image grasps
to network pixels and back, bad input, and that training, evaluation and live detection all call the one function.
"""

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from graspfill.errors import DatasetError, InputError
from graspfill.frames import Intrinsics
from graspfill.grasp import datasets as datasets_module
from graspfill.grasp import detector as detector_module
from graspfill.grasp import preprocess
from graspfill.grasp.checkpoint import export_model, load_model
from graspfill.grasp.datasets import GraspMapDataset, JacquardReader
from graspfill.grasp.detector import GrcnnGraspDetector
from graspfill.grasp.evaluate import evaluate, evaluate_model
from graspfill.grasp.model import ModelConfig
from graspfill.grasp.postprocess import PostprocessSettings, angle_maps, grasps_in_image, to_image
from graspfill.grasp.preprocess import (
    ScaleContext,
    View,
    crop_side,
    encode_width,
    plan_views,
    prepare_view,
    prepare_views,
    square_view,
    tile_views,
)
from graspfill.grasp.rectangles import GraspRectangle
from graspfill.interfaces import ImageGrasp, RGBDFrame

FIELD_MM, LAB_MM = (32.0,), (7.0, 9.0)
CAMERA = Intrinsics.from_fovy(math.radians(42.5), 640, 480)  # config.CameraSpec's defaults


def angle_difference(a: float, b: float) -> float:
    """Of two grasp angles, modulo a half turn (a grasp is symmetric under it), radians in [0, pi/2]."""
    return abs(math.remainder(a - b, math.pi))


def platform(z: float = 0.30, width: int = 640, height: int = 480) -> np.ndarray:
    depth = np.full((height, width), z, np.float32)
    depth[:4] = 0.0  # a few invalid rows, as a real camera gives
    return depth


def context(diameters_mm: tuple[float, ...], intrinsics: Intrinsics = CAMERA) -> ScaleContext:
    return ScaleContext(intrinsics, tuple(d / 1000.0 for d in diameters_mm))


def input_px_per_diameter(view: View, diameter_mm: float, z: float, intrinsics: Intrinsics = CAMERA) -> float:
    return diameter_mm / 1000.0 * math.sqrt(intrinsics.fx * intrinsics.fy) / z * view.scale


# --- the rule -------------------------------------------------------------------------------------------------


def test_lab_is_tiled_to_the_target_and_field_keeps_the_old_square() -> None:
    field = plan_views(platform(), 160, 12.0, context(FIELD_MM))
    assert field == [square_view(480, 640, 160)]  # a field cartridge already spans 22 px in the square
    lab = plan_views(platform(), 160, 12.0, context(LAB_MM))
    assert len(lab) == 9 and len({v.side for v in lab}) == 1
    assert input_px_per_diameter(lab[0], 7.0, 0.30) == pytest.approx(12.0, abs=0.1)  # the thinnest kind
    assert input_px_per_diameter(lab[0], 9.0, 0.30) > 12.0


@pytest.mark.parametrize("z", [0.25, 0.30, 0.40, 0.50])
def test_the_diameter_spans_the_same_input_pixels_at_every_distance(z: float) -> None:
    for diameters in (LAB_MM, (12.0,)):
        (view, *_) = plan_views(platform(z), 160, 12.0, context(diameters))
        assert input_px_per_diameter(view, min(diameters), z) == pytest.approx(12.0, abs=0.1)


def test_crop_is_clamped_to_the_square_and_to_twice_the_camera_resolution() -> None:
    assert crop_side(platform(), context(FIELD_MM), 160, 12.0) == 480
    assert crop_side(platform(), context((1.0,)), 160, 12.0) == 80  # ideal ~27 px: no more than 2x up-sampling
    # Within 10 % of the square: the square itself (one view, not four).
    assert crop_side(platform(), context(FIELD_MM), 160, 23.0) == 480


def test_tiles_cover_the_centred_square_and_overlap() -> None:
    for side in (100, 192, 290, 430):
        views = tile_views(480, 640, 160, side)
        covered = np.zeros((480, 640), bool)
        for v in views:
            x0, y0 = map(int, v.offset)
            covered[y0 : y0 + side, x0 : x0 + side] = True
        assert covered[:, 80:560].all() and not covered[:, :80].any() and not covered[:, 560:].any()
        xs = sorted({int(v.offset[0]) for v in views})
        assert all(b - a <= side * (1 - preprocess.TILE_OVERLAP) + 1 for a, b in itertools.pairwise(xs))


def test_without_px_per_diameter_the_view_is_exactly_the_old_one() -> None:
    rng = np.random.default_rng(3)
    rgb = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
    depth = platform()
    (only,) = prepare_views(rgb, depth, 160)
    old = prepare_view(rgb, depth, 160)
    assert only[2] == old[2] == square_view(480, 640, 160)
    assert np.array_equal(only[0], old[0]) and np.array_equal(only[1], old[1])
    assert "px_per_diameter" not in ModelConfig.preset("grcnn").to_dict()  # model.json / checkpoints unchanged


def test_every_shipped_model_keeps_the_centred_square() -> None:
    shipped = sorted(Path(__file__).resolve().parents[2].glob("models/*grcnn*"))
    assert shipped
    for folder in shipped:
        _, config = load_model(folder)
        assert config.px_per_diameter is None
        assert plan_views(platform(), config.input_size, config.px_per_diameter) == [square_view(480, 640, 160)]


# --- bad input ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("make", "needle"),
    [
        (lambda: plan_views(np.where(platform() > 0, np.nan, 0.0), 160, 8.0, context(LAB_MM)), "NaN"),
        (lambda: plan_views(platform() * 0, 160, 8.0, context(LAB_MM)), "no valid pixel"),
        (lambda: plan_views(platform(), 160, 8.0, None), "cartridge diameters"),
        (lambda: context(()), "diameter is unknown"),
        (lambda: context((0.0,)), "diameter must be"),
        (lambda: context((float("nan"),)), "diameter must be"),
        (lambda: plan_views(platform(0.3, 320, 240), 160, 8.0, context(LAB_MM)), "intrinsics are for"),
        (lambda: plan_views(platform(), 160, float("inf"), context(LAB_MM)), "px_per_diameter"),
    ],
)
def test_bad_input_is_a_one_line_input_error(make, needle: str) -> None:
    with pytest.raises(InputError, match=needle) as caught:
        make()
    assert "\n" not in str(caught.value)


def test_a_scale_aware_detector_needs_the_diameters() -> None:
    config = ModelConfig.preset("grcnn", channels=4, input_size=32, px_per_diameter=8.0)
    model = detector_module.GraspNet(config)
    with pytest.raises(InputError, match="cartridge diameters") as caught:
        GrcnnGraspDetector(model, config, source="models/x")
    assert "\n" not in str(caught.value) and "models/x" in str(caught.value)
    with pytest.raises(InputError, match="diameter must be"):
        GrcnnGraspDetector(model, config, cartridge_diameters_m=(-0.007,))


# --- round trip -----------------------------------------------------------------------------------------------

frames = st.tuples(st.integers(64, 720), st.integers(64, 720))


@settings(max_examples=60, deadline=None)
@given(
    shape=frames,
    fovy=st.floats(30.0, 90.0),
    z=st.floats(0.15, 1.0),
    diameter_mm=st.floats(4.0, 40.0),
    target=st.floats(4.0, 30.0),
    input_size=st.sampled_from([32, 64, 160, 224]),
    where=st.tuples(st.floats(0.0, 1.0), st.floats(0.0, 1.0)),
    angle=st.floats(-math.pi / 2, math.pi / 2, exclude_min=True),
    width=st.floats(2.0, 200.0),
    pick=st.integers(0, 1000),
)
def test_image_grasps_round_trip_through_any_view(
    shape, fovy, z, diameter_mm, target, input_size, where, angle, width, pick
) -> None:
    height, frame_width = shape
    k = Intrinsics.from_fovy(math.radians(fovy), frame_width, height)
    views = plan_views(platform(z, frame_width, height), input_size, target, context((diameter_mm,), k))
    view = views[pick % len(views)]
    x0, y0 = view.offset
    original = GraspRectangle((x0 + where[0] * view.side, y0 + where[1] * view.side), angle, width, width / 2)
    seen = view.to_input(original)  # image -> network pixels (what training targets are drawn from)
    back = to_image(ImageGrasp(seen.center[0], seen.center[1], seen.angle, seen.width, 1.0, seen.height), view)
    assert math.hypot(back.x - original.center[0], back.y - original.center[1]) < 0.5
    assert abs(back.width - original.width) < 0.5 and abs(back.length - original.height) < 0.5
    assert math.degrees(angle_difference(back.angle, original.angle)) < 0.5


def planted(size: int, x: int, y: int, angle: float, width: float) -> np.ndarray:
    maps = np.zeros((4, size, size), np.float32)
    yy, xx = np.mgrid[:size, :size]
    maps[0] = np.exp(-((xx - x) ** 2 + (yy - y) ** 2) / (2 * 3.0**2))
    maps[1], maps[2] = angle_maps(angle)
    maps[3] = encode_width(width, size)
    return maps


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    z=st.floats(0.2, 0.6),
    tile=st.integers(0, 100),
    cell=st.tuples(st.integers(8, 55), st.integers(8, 55)),
    angle=st.floats(-math.pi / 2, math.pi / 2, exclude_min=True),
    width=st.floats(4.0, 30.0),
)
def test_a_grasp_found_in_one_tile_lands_where_it_is_in_the_frame(z, tile, cell, angle, width) -> None:
    """Detection end to end (planted maps in one tile of a scale-aware lab view, empty maps elsewhere)."""
    views = plan_views(platform(z), 64, 8.0, context(LAB_MM))
    assert len(views) > 1
    view = views[tile % len(views)]
    maps = [planted(64, *cell, angle, width) if v is view else np.zeros((4, 64, 64), np.float32) for v in views]
    (grasp,) = grasps_in_image(maps, views, PostprocessSettings())
    expect_x, expect_y, expect_w = view.to_image(cell[0], cell[1], width)
    assert math.hypot(grasp.x - expect_x, grasp.y - expect_y) < 0.5
    assert abs(grasp.width - expect_w) < 0.5
    assert math.degrees(angle_difference(grasp.angle, angle)) < 0.5


def test_the_same_grasp_seen_by_two_overlapping_tiles_is_reported_once() -> None:
    views = plan_views(platform(), 64, 8.0, context(LAB_MM))
    a, b = views[0], views[1]  # horizontal neighbours
    x, y, _ = a.to_image(60, 30)  # inside the overlap
    ax, ay = (x - a.offset[0]) * a.scale, (y - a.offset[1]) * a.scale
    bx, by = (x - b.offset[0]) * b.scale, (y - b.offset[1]) * b.scale
    maps = [np.zeros((4, 64, 64), np.float32) for _ in views]
    maps[0], maps[1] = planted(64, round(ax), round(ay), 0.3, 10), planted(64, round(bx), round(by), 0.3, 10)
    assert len(grasps_in_image(maps, views)) == 1


# --- one function at training, evaluation and run time ---------------------------------------------------------


def scale_aware_set(jacquard_set, diameter_m: float = 0.047, size: int = 80) -> Path:
    """The tests' bar set with a dataset.json that makes the bar (9.6 px thick at 0.5 m) a cartridge kind."""
    root, _ = jacquard_set(n_objects=4, images_per_object=2, size=size)
    meta = {"fovy_deg": 42.5, "size": size, "cartridge_diameters_mm": [diameter_m * 1000.0]}
    (root / "dataset.json").write_text(json.dumps(meta))
    return root


def test_the_three_call_sites_are_preprocess_s_function() -> None:
    assert datasets_module.prepare_views is preprocess.prepare_views
    assert detector_module.prepare_views is preprocess.prepare_views
    # evaluate.py builds its views through GraspMapDataset.views, the ONNX detector imports at call time.


def test_train_eval_and_live_detection_all_call_prepare_views(tmp_path: Path, monkeypatch, jacquard_set) -> None:
    from graspfill.grasp.train import TrainConfig, train

    calls: list[tuple[str, float | None, ScaleContext | None, tuple[int, ...]]] = []

    def spy(where: str):
        def wrapped(rgb, depth, input_size, px_per_diameter=None, context=None):
            calls.append((where, px_per_diameter, context, depth.shape))
            return preprocess.prepare_views(rgb, depth, input_size, px_per_diameter, context)

        return wrapped

    monkeypatch.setattr(datasets_module, "prepare_views", spy("dataset"))
    monkeypatch.setattr(detector_module, "prepare_views", spy("detector"))
    data = scale_aware_set(jacquard_set)
    cfg = TrainConfig(
        data=str(data), out=str(tmp_path / "run"), input_size=32, channels=4, epochs=1, batches_per_epoch=2,
        batch_size=2, val_fraction=0.25, px_per_diameter=6.0,
    )  # fmt: skip
    train(cfg, progress=False)
    trained = [c for c in calls if c[0] == "dataset"]
    assert trained and all(c[1] == 6.0 and c[2] is not None for c in trained)

    shipped = export_model(tmp_path / "run", tmp_path / "models" / "tiny")
    meta = json.loads((shipped / "model.json").read_text())
    assert meta["px_per_diameter"] == 6.0 and meta["scale_rule"] == preprocess.SCALE_RULE

    calls.clear()
    result = evaluate(shipped, data, split="all")
    assert result["px_per_diameter"] == 6.0 and result["n_images"] == 8
    assert len(calls) == 8 and all(c[0] == "dataset" and c[1] == 6.0 for c in calls)
    eval_context = calls[0][2]

    calls.clear()
    detector = GrcnnGraspDetector.from_path(shipped, cartridge_diameters_m=eval_context.diameters_m)
    sample = JacquardReader(data).load(0)
    frame = RGBDFrame(sample.rgb, sample.depth, eval_context.intrinsics, np.eye(4))
    grasps = detector.detect_grasps(frame)
    assert [c[:3] for c in calls] == [("detector", 6.0, eval_context)]  # the same crop as in training and eval

    # ...and the grasps the evaluation scores are the ones the live detector reports.
    model, config = load_model(shipped)
    dataset = GraspMapDataset(JacquardReader(data), [0], 32, 4, px_per_diameter=config.px_per_diameter)
    views, _ = dataset.views(0)
    assert len(views) > 1
    with torch.inference_mode():
        out = model(torch.from_numpy(np.stack([v[0] for v in views]))).numpy()
    scored = grasps_in_image(list(out), [v[2] for v in views], detector.settings)
    assert [(g.x, g.y) for g in scored] == pytest.approx([(g.x, g.y) for g in grasps], abs=1e-3)


def test_a_scale_aware_dataset_without_the_kinds_says_what_to_add(jacquard_set) -> None:
    root, _ = jacquard_set()
    dataset = GraspMapDataset(JacquardReader(root), [0], 32, px_per_diameter=6.0)
    with pytest.raises(DatasetError, match=r"no dataset\.json") as caught:
        dataset[0]
    assert "\n" not in str(caught.value)
    (root / "dataset.json").write_text(json.dumps({"fovy_deg": 42.5, "size": 80}))
    with pytest.raises(DatasetError, match="cartridge_diameters_mm"):
        GraspMapDataset(JacquardReader(root), [0], 32, px_per_diameter=6.0).views(0)
    # ...and nothing changes for a model that is not scale-aware, even with a broken dataset.json.
    (root / "dataset.json").write_text("{not json")
    x, _, view = GraspMapDataset(JacquardReader(root), [0], 32).view(0)
    assert view == square_view(80, 80, 32) and x.shape == (4, 32, 32)


def test_evaluation_of_a_model_that_is_not_scale_aware_is_unchanged(tiny_run) -> None:
    data, run, _ = tiny_run
    model, config = load_model(run)
    reader = JacquardReader(data)
    dataset = GraspMapDataset(reader, list(range(len(reader))), config.input_size, config.in_channels)
    assert all(len(dataset.views(i)[0]) == 1 for i in range(len(dataset)))
    metrics = evaluate_model(model, dataset, batch_size=3)
    assert metrics["n_images"] == len(reader) and 0.0 <= metrics["iou_accuracy"] <= 1.0


def test_the_cell_s_cartridge_kinds_reach_the_live_detector(monkeypatch) -> None:
    """wiring.perception (what every runner calls) hands the scenario's diameters to the grasp detector."""
    from graspfill import wiring
    from graspfill.config import load_scenario
    from graspfill.holes import detector as holes_detector

    seen = {}

    def grasp_from_path(path, settings=None, device="cpu", cartridge_diameters_m=()):
        seen["diameters"] = tuple(cartridge_diameters_m)
        return object()

    monkeypatch.setattr(GrcnnGraspDetector, "from_path", staticmethod(grasp_from_path))
    monkeypatch.setattr(holes_detector.YoloHoleDetector, "from_path", staticmethod(lambda *a, **k: object()))
    lab = load_scenario(Path(__file__).resolve().parents[2] / "scenarios" / "lab.yaml")
    assert wiring.cartridge_diameters(lab) == pytest.approx((0.007, 0.009))
    wiring.perception("models/x", "models/y", cartridge_diameters_m=wiring.cartridge_diameters(lab))
    assert seen["diameters"] == pytest.approx((0.007, 0.009))

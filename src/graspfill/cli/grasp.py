"""`graspfill grasp ...`: the grasp network (info, train, eval, predict, export)."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path

import typer

from graspfill.cli.common import console, emit_json, finite

app = typer.Typer(
    help="Grasp detection with the GR-ConvNet family (grcnn, cbam-grcnn, simam-grcnn): info, train, eval, predict, "
    "export. Conventions, metrics and dataset formats: docs/grasp.md.",
    no_args_is_help=True,
)


class Arch(StrEnum):
    simam_grcnn = "simam-grcnn"
    grcnn = "grcnn"
    cbam_grcnn = "cbam-grcnn"


class Format(StrEnum):
    jacquard = "jacquard"
    cornell = "cornell"


class Depth(StrEnum):
    perfect = "perfect"
    stereo = "stereo"


class Optimizer(StrEnum):
    adam = "adam"
    sgd = "sgd"


class Schedule(StrEnum):
    cosine = "cosine"
    step = "step"
    none = "none"


class SplitMode(StrEnum):
    image = "image"
    object = "object"


class Split(StrEnum):
    val = "val"
    train = "train"
    all = "all"


ARCH_HELP = "Network: simam-grcnn (the paper: SimAM + Mish), grcnn (plain GR-ConvNet) or cbam-grcnn."
FORMAT_HELP = "Dataset layout: jacquard (ID_RGB.png, ID_*_depth.tiff, ID_grasps.txt; also `graspfill data grasp`) "
FORMAT_HELP += "or cornell (pcdXXXXr.png, pcdXXXXd.tiff or pcdXXXX.txt, pcdXXXXcpos.txt)."
DEPTH_HELP = "Jacquard depth file to read: perfect (ID_perfect_depth.tiff) or stereo (ID_stereo_depth.tiff)."
WEIGHTS_HELP = "A training run folder, a checkpoint .pt, or a shipped model folder (weights.pt + model.json)."


@app.command("info")
def info_command(
    arch: Arch = typer.Option(Arch.simam_grcnn, "--arch", help=ARCH_HELP),
    in_channels: int = typer.Option(
        4, "--in-channels", min=1, max=4, help="Input channels: 1 (depth), 3 (RGB) or 4 (RGB-D)."
    ),
    channels: int = typer.Option(
        32, "--channels", min=1, max=512, help="Channel width of the first layer (32 gives ~1.9 M parameters)."
    ),
    input_size: int = typer.Option(
        224, "--input-size", min=32, max=2048, help="Square input side in pixels at which MACs are counted."
    ),
    json_out: bool = typer.Option(False, "--json", help="Print the result as JSON on stdout."),
) -> None:
    """Parameters, size in KB (float32) and multiply-accumulates of a network at an input size."""
    from graspfill.grasp.model import build_model, count_macs, parameter_count

    model = build_model(arch.value, in_channels=in_channels, channels=channels, input_size=input_size)
    params = parameter_count(model)
    result = {
        "arch": arch.value,
        "in_channels": in_channels,
        "channels": channels,
        "input_size": input_size,
        "parameters": params,
        "size_kb": params * 4 / 1024,
        "macs": count_macs(model, input_size),
    }
    if json_out:
        emit_json(result)
    else:
        console.print(
            f"{arch.value}: {params:,} parameters, {result['size_kb']:.0f} KB, "
            f"{result['macs'] / 1e9:.2f} GMACs at {input_size}x{input_size}x{in_channels}"
        )


@app.command("train")
def train_command(
    data: Path = typer.Option(..., "--data", help="Dataset root folder (searched recursively)."),
    format: Format = typer.Option(Format.jacquard, "--format", help=FORMAT_HELP),
    out: Path = typer.Option(..., "--out", help="Run folder: config.json, log.csv, best.pt, last.pt go here."),
    arch: Arch = typer.Option(Arch.simam_grcnn, "--arch", help=ARCH_HELP),
    depth: Depth = typer.Option(Depth.perfect, "--depth", help=DEPTH_HELP),
    in_channels: int = typer.Option(
        4, "--in-channels", min=1, max=4, help="Input channels: 1 (depth), 3 (RGB) or 4 (RGB-D)."
    ),
    channels: int = typer.Option(32, "--channels", min=1, max=512, help="Channel width of the first layer."),
    dropout: float = typer.Option(
        0.1, "--dropout", callback=finite(0.0, 1.0), help="Dropout probability before the four output heads."
    ),
    input_size: int = typer.Option(
        224, "--input-size", min=32, max=2048, help="Network input side: the square view is resized to it."
    ),
    epochs: int = typer.Option(30, "--epochs", min=1, help="Number of epochs (validation and checkpoints after each)."),
    batches_per_epoch: int = typer.Option(
        1000, "--batches-per-epoch", min=1, help="Training batches per epoch (all ranks)."
    ),
    batch_size: int = typer.Option(8, "--batch-size", min=1, help="Images per batch (per process under torchrun)."),
    optimizer: Optimizer = typer.Option(Optimizer.adam, "--optimizer", help="adam or sgd (momentum 0.9)."),
    lr: float = typer.Option(1e-3, "--lr", callback=finite(hi=10.0, above=0.0), help="Initial learning rate."),
    weight_decay: float = typer.Option(0.0, "--weight-decay", callback=finite(0.0, 1.0), help="L2 weight decay."),
    lr_schedule: Schedule = typer.Option(
        Schedule.cosine, "--lr-schedule", help="LR decay per epoch: cosine (to 1% of --lr), step, or none."
    ),
    lr_step: int = typer.Option(10, "--lr-step", min=1, help="With --lr-schedule step: epochs between decays."),
    lr_gamma: float = typer.Option(
        0.5, "--lr-gamma", callback=finite(hi=1.0, above=0.0), help="With --lr-schedule step: factor at each decay."
    ),
    seed: int = typer.Option(123, "--seed", help="Seed of the split, the initial weights and the augmentation."),
    split: SplitMode = typer.Option(
        SplitMode.image, "--split", help="image: random images; object: every image of an object on one side."
    ),
    val_fraction: float = typer.Option(
        0.1, "--val-fraction", callback=finite(0.0, 0.9), help="Fraction of images held out for validation."
    ),
    augment: bool = typer.Option(
        True, "--augment/--no-augment", help="Random rotation, zoom and shift of training images (never validation)."
    ),
    val_images: int = typer.Option(
        0,
        "--val-images",
        min=0,
        help="Validate each epoch on the first N held-out images only (0 = all; for large sets).",
    ),
    workers: int = typer.Option(
        0, "--workers", min=0, help="DataLoader worker processes (0 = load in the main process)."
    ),
    device: str = typer.Option("auto", "--device", help="auto (CUDA if present), cpu, cuda or cuda:N."),
    px_per_diameter: float | None = typer.Option(
        None,
        "--px-per-diameter",
        callback=finite(1.0, 1000.0),
        help="Scale-aware input: crop so the thinnest cartridge spans this many input pixels (needs the set's "
        "dataset.json to give intrinsics and cartridge_diameters_mm); unset: the centred square.",
    ),
    resume: bool = typer.Option(False, "--resume", help="Continue the run in --out from its last.pt."),
    json_out: bool = typer.Option(False, "--json", help="Print the run summary as JSON on stdout."),
) -> None:
    """Train a grasp network (Smooth L1 over the four maps). Also runs under `torchrun --nproc-per-node N` (DDP)."""
    from graspfill.grasp.train import TrainConfig, train

    cfg = TrainConfig(
        data=str(data),
        out=str(out),
        format=format.value,
        depth=depth.value,
        arch=arch.value,
        in_channels=in_channels,
        channels=channels,
        dropout=dropout,
        input_size=input_size,
        epochs=epochs,
        batches_per_epoch=batches_per_epoch,
        batch_size=batch_size,
        optimizer=optimizer.value,
        lr=lr,
        weight_decay=weight_decay,
        lr_schedule=lr_schedule.value,
        lr_step=lr_step,
        lr_gamma=lr_gamma,
        seed=seed,
        split=split.value,
        val_fraction=val_fraction,
        augment=augment,
        val_images=val_images,
        workers=workers,
        device=device,
        px_per_diameter=px_per_diameter,
    )
    import os

    summary = train(cfg, resume=resume)
    if int(os.environ.get("RANK", "0")) != 0:
        return  # under torchrun only rank 0 validates, saves and reports
    if json_out:
        emit_json(summary)
    else:
        console.print(f"best validation IoU accuracy {summary['best_iou_accuracy']:.3f}; checkpoints in {out}")


@app.command("eval")
def eval_command(
    data: Path = typer.Option(..., "--data", help="Dataset root folder."),
    weights: Path = typer.Option(..., "--weights", help=WEIGHTS_HELP),
    format: Format | None = typer.Option(None, "--format", help=FORMAT_HELP + " Default: the run's, else jacquard."),
    depth: Depth | None = typer.Option(None, "--depth", help=DEPTH_HELP + " Default: the run's, else perfect."),
    split: Split = typer.Option(Split.val, "--split", help="Which images: val (held out), train, or all."),
    split_mode: SplitMode | None = typer.Option(
        None, "--split-mode", help="image or object split (default: the run's setting, else image)."
    ),
    val_fraction: float | None = typer.Option(
        None,
        "--val-fraction",
        callback=finite(0.0, 0.9),
        help="Validation fraction (default: the run's setting, else 0.1).",
    ),
    seed: int | None = typer.Option(None, "--seed", help="Split seed (default: the run's seed, else 123)."),
    top_k: int = typer.Option(1, "--top-k", min=1, help="Success if any of the k best grasps matches a ground truth."),
    batch_size: int = typer.Option(8, "--batch-size", min=1, help="Images per forward pass."),
    device: str = typer.Option("cpu", "--device", help="cpu, cuda or cuda:N."),
    json_out: bool = typer.Option(False, "--json", help="Print the metrics as one JSON object on stdout."),
) -> None:
    """Rectangle-metric (IoU) accuracy and pixel-wise accuracy/precision/recall/F1 of a model on a dataset split."""
    from graspfill.grasp.evaluate import evaluate

    result = evaluate(
        weights,
        data,
        format.value if format else None,  # type: ignore[arg-type]
        depth=depth.value if depth else None,  # type: ignore[arg-type]
        split=split.value,
        split_mode=split_mode.value if split_mode else None,
        val_fraction=val_fraction,
        seed=seed,
        batch_size=batch_size,
        top_k=top_k,
        device=device,
    )
    if json_out:
        emit_json(result)
    else:
        console.print(
            f"{result['n_images']} {split.value} images: IoU accuracy {result['iou_accuracy']:.3f}, "
            f"accuracy {result['accuracy']:.3f}, precision {result['precision']:.3f}, recall {result['recall']:.3f}, "
            f"F1 {result['f1']:.3f}, {result['ms_per_image']:.1f} ms/image"
        )


@app.command("predict")
def predict_command(
    rgb: Path = typer.Option(..., "--rgb", help="Colour image (PNG/JPEG)."),
    depth: Path = typer.Option(
        ..., "--depth", help="Depth aligned to the colour image: float TIFF/.npy in metres, or 16-bit PNG/TIFF in mm."
    ),
    weights: Path = typer.Option(..., "--weights", help=WEIGHTS_HELP),
    out: Path | None = typer.Option(None, "--out", help="Write the image with the ranked grasps drawn on it."),
    max_grasps: int = typer.Option(5, "--max-grasps", min=1, max=1000, help="Most grasps to report."),
    threshold: float = typer.Option(
        0.2, "--threshold", callback=finite(0.0, 1.0), help="Smallest quality a grasp may have."
    ),
    min_distance: int = typer.Option(
        5, "--min-distance", min=1, help="Smallest distance between grasps, in network pixels."
    ),
    cartridge_mm: list[float] = typer.Option(
        [],
        "--cartridge-diameter-mm",
        callback=lambda v: [finite(above=0.0, hi=80.0)(x) for x in v],
        help="A cartridge kind's diameter (repeat for several): needed by a scale-aware model.",
    ),
    fovy_deg: float = typer.Option(
        42.5,
        "--fovy-deg",
        callback=finite(10.0, 120.0),
        help="Vertical field of view of the image, degrees (scale-aware model).",
    ),
    json_out: bool = typer.Option(False, "--json", help="Print the grasps as JSON on stdout."),
) -> None:
    """Detect grasps on one RGB-D image: ranked list (full-image pixels) and an overlay picture."""
    import cv2

    from graspfill.grasp.datasets import read_depth, read_rgb
    from graspfill.grasp.detector import GrcnnGraspDetector
    from graspfill.grasp.postprocess import PostprocessSettings, grasp_rectangle

    image = read_rgb(rgb)
    depth_map = read_depth(depth, image.shape[:2])
    settings = PostprocessSettings(max_grasps=max_grasps, quality_threshold=threshold, min_distance=min_distance)
    import math

    from graspfill.frames import Intrinsics

    detector = GrcnnGraspDetector.from_path(
        weights, settings=settings, cartridge_diameters_m=[d / 1000.0 for d in cartridge_mm]
    )
    intrinsics = Intrinsics.from_fovy(math.radians(fovy_deg), image.shape[1], image.shape[0])
    grasps = detector.detect(image, depth_map, intrinsics if detector.config.px_per_diameter is not None else None)
    if out is not None:
        overlay = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
        thick = max(1, round(min(image.shape[:2]) / 320))  # 2 px lines on a 640x480 frame, 1 px on small images
        for rank, grasp in reversed(list(enumerate(grasps))):
            corners = grasp_rectangle(grasp).corners().round().astype("int32")
            colour = (0, 255, 0) if rank == 0 else (0, 200, 255)
            cv2.polylines(overlay, [corners], True, colour, thick)
            cv2.line(overlay, tuple(corners[0]), tuple(corners[3]), (0, 0, 255), thick)  # one jaw, to show the opening
            cv2.putText(
                overlay, str(rank + 1), tuple(corners[1]), cv2.FONT_HERSHEY_SIMPLEX, 0.25 * thick + 0.15, colour, 1
            )
        out.parent.mkdir(parents=True, exist_ok=True)
        if not cv2.imwrite(str(out), overlay):
            from graspfill.errors import InputError

            raise InputError(f"{out}: could not write the overlay image (unknown extension?)")
    result = [
        {
            "rank": i + 1,
            "x": g.x,
            "y": g.y,
            "angle": g.angle,
            "width": g.width,
            "length": g.length,
            "quality": g.quality,
        }
        for i, g in enumerate(grasps)
    ]
    if json_out:
        emit_json({"grasps": result, "overlay": str(out) if out else None})
    else:
        for g in result:
            console.print(
                f"#{g['rank']}: x={g['x']:.1f} y={g['y']:.1f} angle={g['angle']:.3f} rad "
                f"width={g['width']:.1f} px quality={g['quality']:.3f}"
            )
        if not result:
            console.print("no grasp above the quality threshold")


@app.command("export")
def export_command(
    weights: Path = typer.Option(..., "--weights", help=WEIGHTS_HELP),
    out: Path = typer.Option(..., "--out", help="Model folder to write (for example models/NAME)."),
) -> None:
    """Write a shipped model folder (weights.pt state_dict + model.json) from a run or checkpoint."""
    from graspfill.grasp.checkpoint import export_model

    folder = export_model(weights, out, exported_from=str(weights))
    emit_json({"model": str(folder)})

import csv
import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from graspfill.errors import ConfigError, ModelError
from graspfill.grasp.checkpoint import export_model, load_model, read_checkpoint, save_checkpoint
from graspfill.grasp.model import build_model
from graspfill.grasp.train import TrainConfig, grasp_loss, train


def small_config(data: Path, out: Path, **overrides) -> TrainConfig:
    settings = dict(
        data=str(data),
        out=str(out),
        input_size=64,
        channels=8,
        epochs=3,
        batches_per_epoch=10,
        batch_size=4,
        val_fraction=0.25,
        augment=False,
        dropout=0.0,
    )
    return TrainConfig(**{**settings, **overrides})


def test_loss_is_smooth_l1_summed_over_the_four_maps() -> None:
    prediction = torch.zeros(1, 4, 2, 2)
    target = torch.zeros(1, 4, 2, 2)
    target[0, 0] = 0.5  # quality map off by 0.5 everywhere: 0.5 * 0.5^2 = 0.125
    target[0, 3] = 3.0  # width map off by 3: 3 - 0.5 = 2.5
    assert float(grasp_loss(prediction, target)) == pytest.approx(0.125 + 2.5)


def test_training_lowers_the_loss_writes_a_run_and_resumes(jacquard_set, tmp_path: Path) -> None:
    data, _ = jacquard_set(n_objects=4, images_per_object=2)
    out = tmp_path / "run"
    summary = train(small_config(data, out), progress=False)
    losses = [row["train_loss"] for row in summary["history"]]
    assert len(losses) == 3 and losses[-1] < 0.8 * losses[0]
    assert {p.name for p in out.iterdir()} >= {"config.json", "log.csv", "best.pt", "last.pt"}
    config = json.loads((out / "config.json").read_text())
    assert config["model"]["arch"] == "simam-grcnn" and config["train"]["seed"] == 123
    last = read_checkpoint(out / "last.pt")  # weights_only=True: plain data, no pickled module
    assert last["epoch"] == 3 and "optimizer" in last and "scheduler" in last
    with open(out / "log.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert [int(r["epoch"]) for r in rows] == [1, 2, 3] and 0.0 <= float(rows[-1]["iou_accuracy"]) <= 1.0

    assert (summary["n_train"], summary["n_val"]) == (6, 2)
    assert summary["history"][0]["iou_accuracy"] in (0.0, 0.5, 1.0)
    with pytest.raises(ConfigError, match="already holds a run"):
        train(small_config(data, out), progress=False)
    resumed = train(small_config(data, out, epochs=4, val_images=1), resume=True, progress=False)
    assert resumed["n_val"] == 1
    assert [int(r["epoch"]) for r in resumed["history"]] == [1, 2, 3, 4]
    assert read_checkpoint(out / "last.pt")["epoch"] == 4
    with pytest.raises(ModelError, match="was trained with"):
        train(small_config(data, out, epochs=5, channels=16), resume=True, progress=False)


def test_an_interrupted_run_resumes_to_the_same_weights(jacquard_set, tmp_path: Path, monkeypatch) -> None:
    import graspfill.grasp.train as train_module

    data, _ = jacquard_set(n_objects=3, images_per_object=2)
    settings = dict(epochs=2, batches_per_epoch=4, augment=True, dropout=0.2)
    train(small_config(data, tmp_path / "whole", **settings), progress=False)

    real_evaluate, calls = train_module.evaluate_model, []

    def crash_in_epoch_two(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt  # after epoch 1 was saved, before epoch 2 is
        return real_evaluate(*args, **kwargs)

    monkeypatch.setattr(train_module, "evaluate_model", crash_in_epoch_two)
    with pytest.raises(KeyboardInterrupt):
        train(small_config(data, tmp_path / "cut", **settings), progress=False)
    assert read_checkpoint(tmp_path / "cut" / "last.pt")["epoch"] == 1
    monkeypatch.setattr(train_module, "evaluate_model", real_evaluate)
    train(small_config(data, tmp_path / "cut", **settings), resume=True, progress=False)
    whole = read_checkpoint(tmp_path / "whole" / "last.pt")["state_dict"]
    resumed = read_checkpoint(tmp_path / "cut" / "last.pt")["state_dict"]
    assert all(torch.equal(whole[k], resumed[k]) for k in whole)


def test_checkpoint_reloads_to_identical_outputs(tmp_path: Path) -> None:
    torch.manual_seed(0)
    model = build_model("cbam-grcnn", channels=8, input_size=64)
    # Non-trivial batch-norm statistics, so the test also covers buffers.
    model.train()
    with torch.no_grad():
        model(torch.randn(4, 4, 64, 64) * 3 + 1)
    model.eval()
    x = torch.randn(2, 4, 64, 64)
    with torch.no_grad():
        expected = model(x)
    save_checkpoint(tmp_path / "m.pt", model, model.config)
    shipped = export_model(tmp_path / "m.pt", tmp_path / "models" / "tiny")
    for source in (tmp_path / "m.pt", shipped, shipped / "weights.pt"):
        loaded, config = load_model(source)
        assert config == model.config
        with torch.no_grad():
            assert torch.equal(loaded(x), expected)


def test_bad_model_files_are_model_errors_naming_the_path(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match=r"missing\.pt: model file is missing"):
        load_model(tmp_path / "missing.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ModelError, match=r"junk\.pt: not a readable checkpoint"):
        load_model(tmp_path / "junk.pt")
    model = build_model("grcnn", channels=8)
    folder = export_model_from(model, tmp_path / "shipped")
    meta = json.loads((folder / "model.json").read_text())
    (folder / "model.json").write_text(json.dumps({**meta, "channels": 16}))
    with pytest.raises(ModelError, match=r"weights\.pt: weights do not match architecture 'grcnn'"):
        load_model(folder)
    (folder / "model.json").write_text(json.dumps({**meta, "normalisation": {"depth_scale_m": 1.0}}))
    with pytest.raises(ModelError, match="normalisation"):
        load_model(folder)
    (folder / "model.json").unlink()
    with pytest.raises(ModelError, match=r"model\.json is missing"):
        load_model(folder)
    empty = tmp_path / "empty_run"
    empty.mkdir()
    with pytest.raises(ModelError, match=r"no best\.pt"):
        load_model(empty)


def export_model_from(model: torch.nn.Module, folder: Path) -> Path:
    save_checkpoint(folder.parent / "tmp.pt", model, model.config)
    return export_model(folder.parent / "tmp.pt", folder)


def test_two_process_ddp_run_completes(jacquard_set, tmp_path: Path) -> None:
    data, _ = jacquard_set(n_objects=3, images_per_object=2, size=48)
    out = tmp_path / "ddp"
    env = {**os.environ, "GRASPFILL_THREADS": "1", "OMP_NUM_THREADS": "1"}
    command = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        "--nproc-per-node",
        "2",
        "-m",
        "graspfill.cli.main",
        "grasp",
        "train",
        "--data",
        str(data),
        "--out",
        str(out),
        "--input-size",
        "32",
        "--channels",
        "4",
        "--epochs",
        "2",
        "--batches-per-epoch",
        "4",
        "--batch-size",
        "2",
        "--val-fraction",
        "0.34",
        "--device",
        "cpu",
        "--json",
    ]
    result = subprocess.run(command, capture_output=True, text=True, env=env, timeout=240)
    assert result.returncode == 0, result.stderr[-3000:]
    summary = json.loads(result.stdout)  # only rank 0 prints
    assert summary["world_size"] == 2 and len(summary["history"]) == 2
    assert read_checkpoint(out / "last.pt")["epoch"] == 2
    assert json.loads((out / "config.json").read_text())["world_size"] == 2
    model, _ = load_model(out)  # DDP checkpoints load into a plain model (no 'module.' prefixes)
    assert model.config.channels == 4


def test_train_config_rejects_bad_values(jacquard_set, tmp_path: Path) -> None:
    data, _ = jacquard_set(n_objects=2, images_per_object=1)
    base = small_config(data, tmp_path / "x")
    with pytest.raises(ConfigError, match="optimizer"):
        train(replace(base, optimizer="lbfgs"), progress=False)
    with pytest.raises(ConfigError, match="nothing to resume"):
        train(replace(base, out=str(tmp_path / "y")), resume=True, progress=False)


@pytest.mark.slow
def test_a_tiny_network_learns_the_rectangle_metric(jacquard_set, tmp_path: Path) -> None:
    # Bars at random poses: a learnable task. Catches a pipeline that lowers the loss but never places,
    # orients or sizes a grasp right (dead output layer, angle or width encoded differently from decoding).
    data, _ = jacquard_set(n_objects=16, images_per_object=2, size=64, seed=3)
    cfg = small_config(data, tmp_path / "run", epochs=3, batches_per_epoch=50, batch_size=8, lr=2e-3, augment=True)
    summary = train(cfg, progress=False)
    assert summary["best_iou_accuracy"] >= 0.5, summary["history"]  # 0.75-1.0 here; 0 before the fix

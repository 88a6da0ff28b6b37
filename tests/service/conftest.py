"""Fixtures of the service tests: a tiny real grasp network shipped as a model folder."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def tiny_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A shipped-style model folder with a tiny SimAM-GRCNN (Mish, SimAM: the paper's variant)."""
    import torch

    from graspfill.grasp.checkpoint import export_model as ship_model
    from graspfill.grasp.checkpoint import save_checkpoint
    from graspfill.grasp.model import build_model

    torch.manual_seed(0)
    model = build_model("simam-grcnn", channels=4, input_size=32, dropout=0.0).eval()
    # Non-trivial batch-norm statistics, so a wrong export of eval-mode BN would show.
    for m in model.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-0.2, 0.2)
            m.running_var.uniform_(0.5, 1.5)
    root = tmp_path_factory.mktemp("grasp")
    save_checkpoint(root / "run" / "best.pt", model, model.config)
    return ship_model(root / "run", root / "tiny")

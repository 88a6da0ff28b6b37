"""The paper's Table 6 with statistics: every run of an ablation evaluated on held-out sets per scale, as JSON.

    .venv/bin/python benchmarks/grasp_ablation.py --runs runs/ablation --test data/grasp_test \
        [--compare simam-grcnn grcnn] [--out docs/results/grasp_ablation.json]

`--runs` holds one `graspfill grasp train` run folder per architecture and seed (any names; each run's
`config.json` says its architecture, width, input size, scale rule and seed). Each run's `best.pt` is evaluated
on every sub-folder of `--test` (`field`, `lab`: held-out sets generated with seeds used for neither training nor
selection), all images, as `graspfill grasp eval --split all` does.

Reported per variant (architecture x width x input size x `px_per_diameter`) and scale: the rectangle-metric
accuracy of each seed, their mean and sample standard deviation; `balanced` is the mean of the scales'
accuracies (each scale counts alike, however many images its set has), `worst` the lower of them. The variant
best on both scales together is the one with the highest mean `balanced`.

The paired comparison (`--compare A B`, each variant of A against B's of the same width, size and scale rule):
per seed the difference of accuracies (runs paired by their training seed: same data order and initial draw),
its mean with a 95 % Student-t interval over the seeds; and McNemar's exact test over every (seed, image) pair
(`discordant`: images A gets right and B wrong, and the reverse; two-sided binomial p). `verdict` says "A
better" or "B better" only where the t interval excludes 0, else "no difference shown".
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path
from typing import Any

from graspfill import _runtime

_runtime.configure_torch()

from scipy import stats  # noqa: E402

from graspfill.grasp.evaluate import evaluate  # noqa: E402


def run_settings(folder: Path) -> dict[str, Any]:
    """Architecture, width, input size, scale rule and seed of a run, from its config.json."""
    config = json.loads((folder / "config.json").read_text(encoding="utf-8"))
    model, train = config["model"], config["train"]
    return {
        "arch": model["arch"],
        "channels": int(model["channels"]),
        "input_size": int(model["input_size"]),
        "px_per_diameter": train.get("px_per_diameter"),
        "seed": int(train["seed"]),
    }


def variant_of(settings: dict[str, Any]) -> str:
    px = settings["px_per_diameter"]
    scale = "square" if px is None else f"p{px:g}"
    return f"{settings['arch']}-c{settings['channels']}-{settings['input_size']}-{scale}"


def evaluate_runs(runs: Path, test: Path) -> list[dict[str, Any]]:
    """Each run with a best.pt, evaluated on each test sub-folder (per-image outcomes kept)."""
    scales = sorted(p for p in test.iterdir() if p.is_dir()) if test.is_dir() else []
    if not scales:
        raise SystemExit(f"{test} has no held-out sets (one sub-folder a scale)")
    out = []
    for folder in sorted(p for p in runs.iterdir() if (p / "best.pt").is_file()):
        settings = run_settings(folder)
        row: dict[str, Any] = {"run": str(folder), **settings, "variant": variant_of(settings), "scales": {}}
        for scale in scales:
            result = evaluate(folder / "best.pt", scale, split="all", per_image=True)
            row["scales"][scale.name] = {
                "iou_accuracy": result["iou_accuracy"],
                "n_images": result["n_images"],
                "successes": result["successes"],
            }
            print(f"{folder.name} {scale.name}: {result['iou_accuracy']:.3f}", file=sys.stderr)
        accuracies = [s["iou_accuracy"] for s in row["scales"].values()]
        row["balanced"] = statistics.fmean(accuracies)
        row["worst"] = min(accuracies)
        out.append(row)
    return out


def mean_sd(values: list[float]) -> dict[str, Any]:
    return {
        "mean": statistics.fmean(values),
        "sd": statistics.stdev(values) if len(values) > 1 else None,
        "n_seeds": len(values),
        "per_seed": values,
    }


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Per variant: mean and sd over seeds of each scale's accuracy, of `balanced` and of `worst`."""
    variants: dict[str, Any] = {}
    for variant in sorted({r["variant"] for r in rows}):
        mine = sorted((r for r in rows if r["variant"] == variant), key=lambda r: r["seed"])
        scales = sorted({s for r in mine for s in r["scales"]})
        variants[variant] = {
            "seeds": [r["seed"] for r in mine],
            **{s: mean_sd([r["scales"][s]["iou_accuracy"] for r in mine if s in r["scales"]]) for s in scales},
            "balanced": mean_sd([r["balanced"] for r in mine]),
            "worst": mean_sd([r["worst"] for r in mine]),
        }
    return variants


def t_interval(differences: list[float], level: float = 0.95) -> tuple[float, float] | None:
    if len(differences) < 2:
        return None
    mean, sd = statistics.fmean(differences), statistics.stdev(differences)
    half = float(stats.t.ppf(0.5 + level / 2.0, len(differences) - 1)) * sd / len(differences) ** 0.5
    return mean - half, mean + half


def compare(rows: list[dict[str, Any]], a: str, b: str) -> list[dict[str, Any]]:
    """A's variants against B's of the same width, size and scale rule, paired by seed."""
    out = []
    for ra_variant in sorted({r["variant"] for r in rows if r["arch"] == a}):
        rb_variant = ra_variant.replace(a, b, 1)
        pairs = [
            (ra, rb)
            for ra in rows
            if ra["variant"] == ra_variant
            for rb in rows
            if rb["variant"] == rb_variant and rb["seed"] == ra["seed"]
        ]
        if not pairs:
            continue
        scales = sorted(set(pairs[0][0]["scales"]) & set(pairs[0][1]["scales"]))
        result: dict[str, Any] = {"a": ra_variant, "b": rb_variant, "seeds": [ra["seed"] for ra, _ in pairs]}
        for key in [*scales, "balanced"]:
            if key == "balanced":
                diffs = [ra["balanced"] - rb["balanced"] for ra, rb in pairs]
                a_only = b_only = None
            else:
                diffs = [ra["scales"][key]["iou_accuracy"] - rb["scales"][key]["iou_accuracy"] for ra, rb in pairs]
                a_only = b_only = 0
                for ra, rb in pairs:
                    for x, y in zip(ra["scales"][key]["successes"], rb["scales"][key]["successes"], strict=True):
                        a_only += int(x and not y)
                        b_only += int(y and not x)
            interval = t_interval(diffs)
            verdict = "no difference shown"
            if interval is not None and interval[0] > 0:
                verdict = f"{a} better"
            elif interval is not None and interval[1] < 0:
                verdict = f"{b} better"
            entry: dict[str, Any] = {
                "mean_difference": statistics.fmean(diffs),
                "per_seed": diffs,
                "t95": interval,
                "verdict": verdict,
            }
            if a_only is not None and b_only is not None:
                n = a_only + b_only
                p = float(stats.binomtest(a_only, n, 0.5).pvalue) if n else 1.0
                entry["mcnemar"] = {"discordant": [a_only, b_only], "p_two_sided": p}
            result[key] = entry
        out.append(result)
    return out


def without_outcomes(row: dict[str, Any]) -> dict[str, Any]:
    """A run's row as reported: its accuracies, not each image's outcome."""
    scales = {s: {k: x for k, x in m.items() if k != "successes"} for s, m in row["scales"].items()}
    return {**row, "scales": scales}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=Path, required=True, help="folder of training run folders")
    parser.add_argument("--test", type=Path, required=True, help="folder of held-out sets, one per scale")
    parser.add_argument("--compare", nargs=2, default=["simam-grcnn", "grcnn"], metavar=("A", "B"))
    parser.add_argument("--out", type=Path, help="also write the JSON here")
    args = parser.parse_args(argv)
    if not args.runs.is_dir():
        raise SystemExit(f"{args.runs} is not a folder of training runs")
    rows = evaluate_runs(args.runs, args.test)
    if not rows:
        raise SystemExit(f"{args.runs} has no run with a best.pt")
    variants = summarise(rows)
    best = max(variants, key=lambda v: variants[v]["balanced"]["mean"])
    report = {
        "runs": [without_outcomes(r) for r in rows],
        "variants": variants,
        "best_on_both_scales": best,
        "comparison": compare(rows, *args.compare),
    }
    text = json.dumps(report, indent=2)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n", encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

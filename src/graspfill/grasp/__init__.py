"""Grasp detection: the GR-ConvNet family (plain, CBAM, SimAM), the rectangle metric, datasets, training and
evaluation.

- `model`: `build_model("simam-grcnn" | "grcnn" | "cbam-grcnn", in_channels=4, channels=32, dropout=0.1)`
- `rectangles`: `GraspRectangle`, `grasp_success`, `PixelConfusion`
- `preprocess`: the single square view, depth normalisation and width encoding used everywhere
- `postprocess`: output maps -> ranked `ImageGrasp`s
- `datasets`: Cornell and Jacquard readers, splits, training-only augmentation
- `train`, `evaluate`, `checkpoint`: runs, metrics, loading (`load_model`) and shipping (`export_model`)
- `detector`: `GrcnnGraspDetector.from_path(path)`, the live `GraspDetector`

Conventions and metric definitions: docs/grasp.md.
"""

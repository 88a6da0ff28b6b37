"""Grasp detection: the GR-ConvNet family (plain, CBAM, SimAM), the rectangle metric, datasets, training and
evaluation."""

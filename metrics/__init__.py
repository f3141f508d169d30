"""Metrics: every number in a result is declared once (`registry.METRICS`) and computed here, the
same way for every backend."""

from trhbench.metrics.core import circle_fit, curvature_profile, tip_angle_from_centreline
from trhbench.metrics.registry import METRIC_NAMES, METRICS, Metric, compute

__all__ = ["METRICS", "METRIC_NAMES", "Metric", "circle_fit", "compute", "curvature_profile",
           "tip_angle_from_centreline"]

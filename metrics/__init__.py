"""Metrics: every number in a result is computed here, once, the same way for every backend."""

from trhbench.metrics.core import (METRIC_NAMES, circle_fit, compute, curvature_profile, reference,
                                   tip_angle_from_centreline)

__all__ = ["METRIC_NAMES", "circle_fit", "compute", "curvature_profile", "reference", "tip_angle_from_centreline"]

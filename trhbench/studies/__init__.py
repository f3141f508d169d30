"""The studies layer: many runs of one question: parameter sweeps, calibration against measured
curves, design search, and validation on seeded scenario families against declared claims."""

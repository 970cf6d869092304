"""Per-participant threshold calibration (paper Section IV, third paragraph)."""

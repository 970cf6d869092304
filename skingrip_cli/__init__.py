"""skingrip: run, calibrate and analyse the SkinGrip bed-bathing study."""

__version__ = "0.1.0"

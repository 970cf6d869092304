"""What a study asks each of its cameras for (a plain record, stored with the study's devices
and with every image's provenance; :mod:`skingrip_cli.imaging.camera` applies it to a camera)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

from skingrip_cli.errors import UsageError


@dataclass(frozen=True)
class CameraSettings:
    """What every capture of a study asks its cameras for. Automatic exposure, white balance and
    focus are always off; these are the fixed values (V4L2 units: :mod:`skingrip_cli.imaging.camera` says which)."""

    width: int = 1280
    height: int = 720
    exposure: float = 156.0
    """V4L2 exposure_absolute in 100 µs units (156 = 15.6 ms); set it for the room's light."""
    white_balance_k: int = 4600
    """White balance temperature in kelvin (4600: mixed fluorescent/daylight ward lighting)."""
    focus: float = 30.0
    """V4L2 focus_absolute (driver units; about half a metre on common UVC webcams)."""
    warmup_frames: int = 5
    """Frames read and dropped before the one kept (they settle the sensor; the frozen check uses them)."""
    roi: tuple[int, int, int, int] | None = None
    """The region of interest ``(x, y, w, h)`` in px: where the limb lies in this view. Nothing
    outside it is ever limb or cream (the holder's posts, the bed rail, the robot). None: all."""

    def __post_init__(self):
        problems = []
        if not (isinstance(self.width, int) and isinstance(self.height, int)) or self.width <= 0 or self.height <= 0:
            problems.append(f"size {self.width}x{self.height} must be two positive whole numbers")
        elif self.width > 8192 or self.height > 8192:
            problems.append(f"size {self.width}x{self.height} is larger than any camera (8192 at most)")
        for name in ("exposure", "focus"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v < 0:
                problems.append(f"{name} {v!r} must be a number >= 0")
        if not isinstance(self.white_balance_k, int) or isinstance(self.white_balance_k, bool) or not 1000 <= self.white_balance_k <= 12000:
            problems.append(f"white balance {self.white_balance_k!r} K must be a whole number of kelvin, 1000-12000")
        if not isinstance(self.warmup_frames, int) or isinstance(self.warmup_frames, bool) or not 0 <= self.warmup_frames <= 100:
            problems.append(f"warm-up frames {self.warmup_frames!r} must be a whole number, 0-100")
        if self.roi is not None:
            roi = tuple(self.roi)
            if (len(roi) != 4 or not all(isinstance(v, int) and not isinstance(v, bool) for v in roi) or roi[0] < 0
                    or roi[1] < 0 or roi[2] <= 0 or roi[3] <= 0):
                problems.append(f"region of interest {self.roi!r} must be x,y,w,h: whole numbers, x and y >= 0, w and h > 0")
            elif not problems and (roi[0] + roi[2] > self.width or roi[1] + roi[3] > self.height):
                problems.append(f"region of interest {','.join(map(str, roi))} reaches beyond the {self.width}x{self.height} image")
            else:
                object.__setattr__(self, "roi", roi)
        if problems:
            raise UsageError("camera settings: " + "; ".join(problems) + "; nothing was changed")

    def to_dict(self) -> dict:
        """The settings as stored (a region of interest only when one is set)."""
        d = asdict(self)
        if d["roi"] is None:
            del d["roi"]
        else:
            d["roi"] = list(d["roi"])
        return d

    @classmethod
    def from_dict(cls, d: dict | None) -> "CameraSettings":
        """From :meth:`to_dict`'s form; keys missing take the defaults, unknown keys are ignored
        (settings stored by a later version still load)."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in (d or {}).items() if k in names})

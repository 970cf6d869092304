"""``skingrip segment IMAGE``: the automatic cream mask of one image (the limb, then the cream on it).

Prints one line (or, with ``--json``, ``{"cream_px", "limb_px", "width", "height", "confidence",
"needs_review", "doubts", "reference"}``: how far the mask can be trusted, from what the image
itself can check, and why not); ``--reference BARE_IMAGE`` segments against a photo of the same
view without cream (the line says which way it was found); with ``--mask-out FILE`` also writes
the cream mask as a PNG (0/255). A missing file or one that is not an image, or a reference of
another size, exits 2 with one message. OpenCV is imported only when the command runs.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Optional

import typer


def segment(
    image: Annotated[Path, typer.Argument(help="The image (PNG, JPEG...) of one camera view.", show_default=False)],
    as_json: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
    mask_out: Annotated[
        Optional[Path], typer.Option("--mask-out", help="Write the cream mask here (PNG, 0/255).", show_default=False)
    ] = None,
    roi: Annotated[
        Optional[str], typer.Option("--roi", metavar="x,y,w,h", help="Only this region (px) holds the limb.", show_default=False)
    ] = None,
    reference: Annotated[
        Optional[Path],
        typer.Option("--reference", metavar="BARE_IMAGE", help="The same view without cream (same camera and light): "
                     "the cream is found as what changed.", show_default=False),
    ] = None,
):
    """Segment the cream on the limb in IMAGE automatically and print its area in pixels."""
    from skingrip_cli.cli.options import parse_roi
    from skingrip_cli.errors import UsageError
    from skingrip_cli.imaging.segment import confidence, confidence_against, read_image, segment_against, write_mask
    from skingrip_cli.imaging.segment import segment as run_segment

    region = None
    if roi is not None:
        region = parse_roi(roi)
        if region is None or region[2] <= 0 or region[3] <= 0:
            raise UsageError(f"--roi {roi!r}: give x,y,w,h in pixels, w and h above 0 (e.g. --roi 80,120,480,240)")
    img = read_image(image)
    if region is not None and (region[0] + region[2] > img.shape[1] or region[1] + region[3] > img.shape[0]):
        raise UsageError(f"--roi {roi}: reaches beyond the {img.shape[1]}x{img.shape[0]} image")
    if reference is not None:
        bare = read_image(reference)
        if bare.shape != img.shape:
            raise UsageError(f"--reference {reference}: {bare.shape[1]}x{bare.shape[0]}, but {image} is "
                             f"{img.shape[1]}x{img.shape[0]}: the reference is the same view from the same camera")
        seg = segment_against(img, bare, roi=region)
        conf = confidence_against(img, bare, seg, roi=region)
    else:
        seg = run_segment(img, roi=region)
        conf = confidence(img, seg, roi=region)
    if mask_out is not None:
        write_mask(mask_out, seg.cream)
    height, width = img.shape[:2]
    if as_json:
        doc = {"image": str(image), "cream_px": seg.cream_px, "limb_px": seg.limb_px, "width": width, "height": height,
               "confidence": round(conf.value, 3), "needs_review": conf.needs_review, "doubts": list(conf.reasons),
               "reference": str(reference) if reference is not None else None}
        if mask_out is not None:
            doc["mask"] = str(mask_out)
        typer.echo(json.dumps(doc))
        return
    if reference is not None:  # the cream is what changed: the limb itself is not measured
        line = f"{image}: cream {seg.cream_px} px, image {width}x{height}, against the reference {reference}"
    else:
        share = 100.0 * seg.cream_px / seg.limb_px if seg.limb_px else 0.0
        line = (f"{image}: cream {seg.cream_px} px on a limb of {seg.limb_px} px ({share:.1f} %), image {width}x{height}"
                " (no reference: the limb found against the sheet)")
    if mask_out is not None:
        line += f"; mask written to {mask_out}"
    if conf.needs_review:
        line += f"; DOUBTFUL (confidence {conf.value:.1f}: {'; '.join(conf.reasons)}): have a person review it"
    typer.echo(line)

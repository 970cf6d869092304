"""Taking the before and after images of one attempt, one per view, and measuring them; and the
reference views of the bare limb that the masks of every later image of that limb and view are
found against.

Which attempt: before images belong to the attempt about to be run (the slot's next attempt,
unless its latest attempt is still running) and after images to the slot's latest attempt. An
after image needs the attempt's before images: without them no view can be scored, so it is
refused with nothing stored. Each image is stored losslessly with its camera settings and
sha256; its automatic cream mask is computed at once (and, on rigs with a simulated participant,
the true mask beside it); once both images of a view exist the automatic score is recorded.
With a reference of the limb and view (``--when reference``, attempt 0 of the slot it was taken
for), the automatic mask is found against it (:func:`~skingrip_cli.imaging.segment.segment_against`,
an after image with its before image's cream colour); without one, from the image alone.

On the sim and emulated rigs the cameras look at the simulated limb: before a trial, its cream
as applied; after it, the cream the trial left, which the trial saved (:func:`save_sim_cream`).
Nothing here prints.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from skingrip_cli.errors import StudyError, UsageError
from skingrip_cli.protocol import VIEWS
from skingrip_cli.study import images as IS
from skingrip_cli.study.study import Study


@dataclass(frozen=True)
class Taken:
    view: str
    image: IS.ImageRow
    automatic: IS.MaskRow | None  # None for a reference (no cream to find)
    limb_px: int
    against: IS.ImageRow | None = None
    """The reference the mask was found against (None: from the image alone)."""
    how: str = ""
    """How the mask was found, in words: against the reference, or from the image alone and why."""


@dataclass
class CaptureReport:
    participant: str
    slot: int
    attempt: int
    phase: str
    taken: list[Taken] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    """view -> why its camera gave no image (the message names the view and what to check)."""
    scored: list = field(default_factory=list)
    unscored: list = field(default_factory=list)
    limb: str = ""
    """The limb the images show (the slot's)."""

    @property
    def complete(self) -> bool:
        return not self.failed


# ---------------------------------------------------------------- which attempt


def target_attempt(study: Study, pid: str, slot: int, phase: str, attempt: int | None = None) -> int:
    from skingrip_cli.study import attempts as A
    from skingrip_cli.study.questionnaire import resolve_attempt

    phase = IS.check_phase(phase)
    if phase == IS.REFERENCE:
        return 0
    if attempt is not None:
        if phase == "before":
            return int(attempt)
        return resolve_attempt(study, pid, slot, attempt)
    latest = A.latest_attempt(study, pid, slot)
    if phase == "before":
        if latest is not None and latest["status"] == "running":
            return int(latest["attempt"])
        return A.next_attempt_number(study, pid, slot)
    return resolve_attempt(study, pid, slot, None)


def _check_after(study: Study, pid: str, slot: int, attempt: int) -> None:
    if not [i for i in IS.current_images(study, pid, slot, attempt) if i.phase == "before"]:
        raise UsageError(
            f"{pid} slot {slot} attempt {attempt} has no before images: an after image cannot be scored without one; "
            f"nothing was stored (before images are taken with the cream on, before the trial: "
            f"skingrip capture --participant {pid} --slot {slot} --when before)"
        )


# ---------------------------------------------------------------- the simulated limb's cream


def sim_cream_path(study: Study, pid: str, slot: int, attempt: int) -> Path:
    return study.root / IS.SIM_CREAM_DIR / pid / f"{pid}_slot-{slot}_attempt-{attempt}_cream.npy"


def save_sim_cream(study: Study, pid: str, slot: int, attempt: int, cream: np.ndarray) -> None:
    """Keep the cream a simulated trial left, for its after images (at the trial's end)."""
    path = sim_cream_path(study, pid, slot, attempt)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npy")
    try:
        np.save(tmp, np.asarray(cream, np.float32))
        tmp.replace(path)
    finally:  # a write the disk refused leaves no part of the file
        tmp.unlink(missing_ok=True)


def scene_params(study: Study, pid: str, limb: str) -> dict:
    """What the simulated cameras need of ``pid``'s ``limb`` besides its cream: its measurements,
    the participant's skin tone, their skin's own texture and the room they lie in (the sheet,
    the holder, the light and the shadow, from the study's seed: keyword arguments of a Scene)."""
    from skingrip_cli.imaging.scene import look_for, skin_tone_for
    from skingrip_cli.sim.setup import participant_index, sim_seed
    from skingrip_cli.study.participants import limb_measurements

    m = limb_measurements(study, pid)[limb]
    index = participant_index(study, pid)
    return {"length_m": m.length_cm / 100.0, "diameters_m": tuple(d / 100.0 for d in m.diameters_cm),
            "tone": skin_tone_for(index), "texture_seed": sim_seed(study.seed, index, 6, 1 if limb == "arm" else 2),
            "look": look_for(study.seed, index)}


def needs_reference(study: Study, pid: str, slot: int) -> bool:
    """Whether the bare limb of ``slot`` is still to be photographed before its first cream: the
    protocol creams it and no view of that limb has a reference yet."""
    return bool(study.protocol.cream.sections) and not any(IS.reference_for(study, pid, slot, view) for view in VIEWS)


def limb_scene(study: Study, pid: str, limb: str, cream: np.ndarray):
    """The simulated ``limb`` of ``pid`` with ``cream`` on it, as the simulated cameras see it."""
    from skingrip_cli.imaging.scene import Scene

    return Scene(cream=np.asarray(cream, float), **scene_params(study, pid, limb))


def sim_scene(study: Study, pid: str, slot: int, attempt: int, phase: str):
    """The simulated limb as the cameras see it before or after an attempt."""
    from skingrip_cli.sim.cleaning import CreamGrid
    from skingrip_cli.study import attempts as A
    from skingrip_cli.study.participants import limb_measurements

    limb = A.slot_row(study, pid, slot)["limb"]
    p = study.protocol
    if phase in ("before", IS.REFERENCE):
        m = limb_measurements(study, pid)[limb]
        cream = CreamGrid(m.length_cm / 100.0, p.measurements.sections, p.cream.sections).initial
        if phase == IS.REFERENCE:
            cream = np.zeros_like(cream)  # the bare limb
    else:
        path = sim_cream_path(study, pid, slot, attempt)
        if not path.exists():
            raise StudyError(f"{pid} slot {slot} attempt {attempt}: the simulated trial left no record of its cream, "
                             "so there is nothing for the simulated cameras to see")
        cream = np.load(path).astype(float)
    return limb_scene(study, pid, limb, cream)


def frame_seed(study: Study, pid: str, slot: int, attempt: int, phase: str, take: int) -> int:
    """The simulated cameras' noise for one capture: deterministic for the study's seed."""
    from skingrip_cli.sim.setup import participant_index, sim_seed

    return sim_seed(study.seed, participant_index(study, pid), 7, slot, attempt, IS.WHEN.index(phase), take)


# ---------------------------------------------------------------- capture


def capture(study: Study, pid: str, slot: int, phase: str, *, attempt: int | None = None, views=None) -> CaptureReport:
    """Take and store one image per view (after the camera's warm-up frames), with its automatic
    mask; a camera that fails is reported in ``failed`` and the others still run."""
    from skingrip_cli.imaging.camera import CameraError
    from skingrip_cli.rig import registry
    from skingrip_cli.study.attempts import resolve_slot, slot_row
    from skingrip_cli.study.participants import require_active, require_participant
    from skingrip_cli.usecases.camera_sources import open_cameras

    phase = IS.check_phase(phase)
    (require_participant if phase == "after" else require_active)(study, pid)  # no trial comes after a withdrawal
    slot = resolve_slot(study, pid, slot)
    views = [IS.check_view(v) for v in (views or VIEWS)]
    attempt = target_attempt(study, pid, slot, phase, attempt)
    if phase == "after":
        _check_after(study, pid, slot, attempt)
    simulated = registry.backend(study.rig).simulated_world
    scene = sim_scene(study, pid, slot, attempt, phase) if simulated else None
    report = CaptureReport(pid, slot, attempt, phase, limb=slot_row(study, pid, slot)["limb"])
    take = 1 + max((i.take for i in IS.current_images(study, pid, slot, attempt, phases=(phase,))), default=0)
    seed = frame_seed(study, pid, slot, attempt, phase, take)
    with open_cameras(study, (lambda: scene) if simulated else None, views=views, seed=seed) as cameras:
        frames = _grab_all(cameras, views)
        for view in views:
            cam, frame = cameras[view], frames[view]
            if isinstance(frame, CameraError):
                report.failed[view] = str(frame)
                continue
            settings = {"asked": cam.settings.to_dict(), "reported": frame.reported}
            image = IS.add_image(study, pid, slot, attempt, view, phase, frame.image, camera_source=cam.source_label,
                                 camera_settings=settings)
            if phase == IS.REFERENCE:
                report.taken.append(Taken(view, image, None, 0))
                continue
            seg, conf, against, how = _automatic(study, image, frame.image, cam.settings.roi)
            auto = IS.add_mask(study, image.id, seg.cream, "automatic", limb=seg.limb, confidence=conf)
            if scene is not None:
                _store_truth(study, image, scene, view, frame.image.shape)
            report.taken.append(Taken(view, image, auto, seg.limb_px, against, how))
    if phase == IS.REFERENCE:
        return report
    if phase == "after" or any(i.phase == "after" for i in IS.current_images(study, pid, slot, attempt)):
        from skingrip_cli.study.scoring import rescore

        report.scored, report.unscored = rescore(study, pid, slot, attempt, views=[t.view for t in report.taken])
    return report


def _automatic(study: Study, image: IS.ImageRow, frame: np.ndarray, roi):
    """The automatic mask of a trial's image, its confidence and the reference it was found against.

    Against the newest reference of the limb and view (of the image's size) where there is one:
    in every room the renderer draws it is the more exact method, in the pale blue sheet's too
    (``benchmarks/segmentation.py --reference``); the after image with its before image's cream
    colour, so that both masks of a score are found alike. Without one, from the image alone."""
    from skingrip_cli.imaging.segment import confidence, confidence_against, segment, segment_against

    ref = IS.reference_for(study, image.participant, image.slot, image.view)
    how = "without a reference"
    if ref is not None and (ref.width, ref.height) != (image.width, image.height):
        how = f"without a reference (the reference is {ref.width}x{ref.height})"
    elif ref is not None:
        bare = IS.load_image(study, ref)
        white = None
        if image.phase == "after":
            before = next((IS.load_image(study, i) for i in IS.current_images(study, image.participant, image.slot, image.attempt)
                           if i.view == image.view and i.phase == "before"), None)
            white = None if before is None else segment_against(before, bare, roi=roi).white
        seg = segment_against(frame, bare, roi=roi, white=white)
        return seg, confidence_against(frame, bare, seg, roi=roi), ref, "against the reference"
    seg = segment(frame, roi=roi)  # the view's region of interest, if set
    return seg, confidence(frame, seg, roi=roi), None, how


def _grab_all(cameras, views) -> dict:
    """Every view's frame at the same moment: the cameras are read side by side (OpenCV waits for
    frames outside the GIL), a CameraError standing for a view's missing frame."""
    from concurrent.futures import ThreadPoolExecutor

    from skingrip_cli.imaging.camera import CameraError

    def one(view):
        try:
            return cameras[view].grab()
        except CameraError as exc:
            return exc

    with ThreadPoolExecutor(max_workers=len(views)) as pool:
        return dict(zip(views, pool.map(one, views)))


def _store_truth(study: Study, image: IS.ImageRow, scene, view: str, shape) -> None:
    """The sim's own true mask of the image (the scene's, whatever the frame's noise)."""
    from skingrip_cli.imaging.scene import render_view

    truth = render_view(scene, view, 0)
    if truth.cream.shape == tuple(shape[:2]):
        IS.add_mask(study, image.id, truth.cream, "truth", limb=truth.limb)

"""The study's primary outcome, measured from images (paper Section V-A, Fig. 4b).

Three cameras (top, side, bottom) photograph the limb before and after every trial; the cream
on it is segmented automatically, reviewed in a local page, and the cleaning % per view is
(A_b - A_a) / A_b from the before/after masks of one attempt.

Modules:

* :mod:`.scene`   - the sim rig's cameras: renders of the simulated limb and its cream, with the true masks
* :mod:`.segment` - the automatic cream mask (the limb first, then the cream on it)
* :mod:`.quality` - Dice and the cleaning error of a mask against another
* :mod:`.camera`  - OpenCV capture with fixed settings and the frame checks (black, saturated, frozen)
* :mod:`.mjpeg`   - the emulated rig's cameras: an MJPEG stream over HTTP on 127.0.0.1
* :mod:`.sources` - which cameras a rig uses
* :mod:`.store`   - image and mask files and rows in the study (never overwritten)
* :mod:`.capture` - taking one image per view for an attempt and scoring it
* :mod:`.review`, :mod:`.label_import`, :mod:`.agreement` - the review page, imported labels, reviewer agreement
"""

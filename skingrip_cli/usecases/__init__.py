"""The use cases: one study-day task each (a session, a trial, a calibration, a registration, the
captures, the review page, the bench, the demo, the checks of a rig), over the store and the devices."""

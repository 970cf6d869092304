"""Running one trial: the control loop over the rig, and the runner that records it."""

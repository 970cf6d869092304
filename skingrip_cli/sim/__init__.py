"""The simulated rig's physics and the simulated participant."""

"""The rig: small interfaces (capacitance source, tendon motors, robot) with named backends."""

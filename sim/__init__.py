"""sim: the quadcopter physics process (paper model, airframes, sensors, HIL lockstep server)."""

"""fcu: the autopilot process (estimator, cascaded control, modes, arming, MAVLink endpoint)."""

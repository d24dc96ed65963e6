"""The fcu's MAVLink edge: transports, the HIL link to the sim, and GCS protocol handlers."""

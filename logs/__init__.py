"""logs: MCAP recording of all traffic, crash-tolerant reading, replay, conversion, plots."""

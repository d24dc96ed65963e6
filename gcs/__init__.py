"""gcs: ground tooling (launcher, fly/mission/params CLI, telemetry, replay, plots, gestures)."""

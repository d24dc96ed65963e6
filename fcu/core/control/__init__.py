"""Pure controllers (PX4 split: update / reset / status), mixer and motor output shaping."""

"""The control law, as pure functions of numbers: hull, alignment, scale, PID, unicycle.

Nothing here does I/O or imports zenoh, rerun or matplotlib (tests/fleet/test_layers.py)."""

"""Targets seen with a robot's own scanner: detection in a scan, tracking, and the fusion of
teammates' tracks. Pure NumPy and SciPy (the ``[tracking]`` extra), no I/O
(docs/sensing.md)."""

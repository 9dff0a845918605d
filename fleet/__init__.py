"""The encirclement fleet's shared library, one package per layer.

- :mod:`fleet.control`: the paper's control law as pure functions (hull, alignment, scale, PID,
  unicycle) and the robot models; no I/O.
- :mod:`fleet.config`: scenario, fleet and rig files (schema, TOML loading, target paths).
- :mod:`fleet.wire`: key expressions, messages, the Zenoh session, ROS 2 cmd_vel, runtime pieces.
- :mod:`lab.eval`: the lockstep evaluator, metrics, Table II, run series.
- :mod:`lab.viz`: rerun recordings and summary pictures.
- :mod:`lab.live`: ``fleet up``, its monitor, the recorder, the router, progress lines.
- :mod:`lab.bench`: benchmarks that print their figures.

:mod:`lab.cli` is the ``fleet`` command. Lower layers never import higher ones
(``tests/fleet/test_layers.py`` checks what the pure ones may load).
"""

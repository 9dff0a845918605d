"""The robot's core library, one package per layer (CONTRIBUTING.md, "Two floors").

:mod:`fleet.control` (the paper's law, pure), :mod:`fleet.perception` (detection, tracking and
fusion, pure), :mod:`fleet.wire` (keys, messages, ROS 2 cmd_vel), :mod:`fleet.config` (the
files), :mod:`fleet.security` (keys, certificates, access control) and :mod:`fleet.node` (what
every process shares); the robot's processes are ``robot_agent`` and ``robot_guard``. The lab's
apps (``lab``, ``sim``, ``mocap_bridge``) import these, never the other way
(``tests/test_floors.py``).
"""

"""robot-guard: the only writer to a robot's base (see robot_guard.guard, robot_guard.process)."""

"""The wire: key expressions, messages, the one way to configure a Zenoh session, ROS 2
cmd_vel, and the small runtime pieces every process shares."""

"""Kinematic simulator process; arrives with the Zenoh runtime."""

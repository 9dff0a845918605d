"""Motion-capture bridge process; arrives with the Zenoh runtime."""

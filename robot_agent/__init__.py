"""Robot agent process (one per robot); arrives with the Zenoh runtime."""

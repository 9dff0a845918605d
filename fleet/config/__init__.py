"""Files: the scenario and fleet-file schema, TOML reading with --set overrides and one-line
errors, rig files, and target paths. May import msgspec, never zenoh, rerun or matplotlib."""

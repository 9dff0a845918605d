"""The live fleet: fleet up, its monitor, the recorder, the router, progress lines."""

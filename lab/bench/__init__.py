"""Benchmarks that print their figures as JSON: control step, transport, recorder."""

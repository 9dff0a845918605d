"""Shared library of the encirclement fleet: control math, scenarios, metrics, evaluation."""

"""Rotations, planes and point-cloud utilities."""

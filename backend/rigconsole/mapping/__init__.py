"""Mapping: scan patterns, the range sensors' voltage -> distance calibration, point clouds."""

"""Convex, physically consistent identification of inertial and friction parameters."""

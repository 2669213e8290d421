"""Errors of the identification: bad requests, and solver results that cannot be trusted."""

from mboreplay.errors import MboreplayError


class IdentificationError(MboreplayError):
    """Identification cannot run as asked (no usable samples, a bad option)."""


class SolverError(IdentificationError):
    """A convex program failed, or its solution did not pass verification."""

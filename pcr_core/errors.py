"""Exceptions raised by pcr_core. Bad input never changes state; it raises one of these."""


class PCRError(Exception):
    """Base class for all pcr_core errors."""


class PCRInputError(PCRError, ValueError):
    """Invalid input: NaN/inf, wrong shape, out-of-range value, unreadable/corrupt file."""


class ConvergenceError(PCRError, RuntimeError):
    """A solver did not converge (raised only where the caller asks for it)."""

    def __init__(self, message, result=None):
        super().__init__(message)
        self.result = result

"""The ``pcr`` command line. Each area registers its sub-commands in its own module."""
from pcr_core.cli.main import main

__all__ = ["main"]

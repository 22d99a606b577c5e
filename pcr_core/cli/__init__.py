"""The ``pcr`` command line (entry point ``pcr_core.cli.main:main``). Each area registers its
sub-commands in its own module."""

"""The ``ackermann`` command line (Typer + Hydra) over :mod:`ackermann.core`."""

DISTRIBUTION = "ackermann-runner"  # the installed distribution's name (its version, metadata)

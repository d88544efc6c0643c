"""``python -m ackermann.cli``: the ``ackermann`` command."""

from ackermann.cli.app import main

main()

"""``python -m ackermann``: the ``ackermann`` command (this folder is the ``ackermann``
namespace's own portion: only this file; the packages are ackermann.cli, .core, .conf)."""

from ackermann.cli.app import main

main()

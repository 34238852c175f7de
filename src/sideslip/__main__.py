"""``python -m sideslip``: the ``sideslip`` command."""

from sideslip.cli import main

main()

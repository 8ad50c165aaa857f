"""``python -m droneoffline.cli``: the ``droneoffline`` command."""

from droneoffline.cli import main

main()

"""``python -m zsb_replay`` is the ``zsb-replay`` command."""

from .cli import main

main(prog_name="zsb-replay")

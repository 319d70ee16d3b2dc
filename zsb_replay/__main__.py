"""``python -m zsb_replay`` is the ``zsb-replay`` command."""

from .cli import entry

entry()

"""``python -m odt_cli`` runs the ``odt`` command."""

from .cli import run

run()

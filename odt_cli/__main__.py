"""``python -m odt_cli`` runs the ``odt`` command."""

import sys

try:
    from .cli import run
except KeyboardInterrupt:  # Ctrl-C while starting up: no traceback
    sys.stderr.write("Error: interrupted\n")
    sys.exit(130)

run()

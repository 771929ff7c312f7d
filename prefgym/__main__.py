"""``python -m prefgym`` runs the ``prefgym`` command."""

import sys

from prefgym.cli import main

sys.exit(main())

"""``python -m crux_mj`` runs the CLI."""

import sys

from .cli import main

sys.exit(main())

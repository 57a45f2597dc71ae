"""``python -m nmsim`` runs the CLI."""

import sys

from nmsim.cli.main import main

sys.exit(main())

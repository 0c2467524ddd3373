"""``python -m takead``: the ``takead`` command (for jobs whose code comes in a runtime env working_dir)."""

import sys

from takead.app.cli import main

sys.exit(main())

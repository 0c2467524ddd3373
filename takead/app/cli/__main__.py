import sys

from takead.app.cli import main

sys.exit(main())

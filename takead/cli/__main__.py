import sys

from takead.cli import main

sys.exit(main())

import sys

from reformation.cli import main

sys.exit(main())

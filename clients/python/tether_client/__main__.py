"""python3 -m tether_client COMMAND ...: see tether_client/cli.py or --help."""

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())

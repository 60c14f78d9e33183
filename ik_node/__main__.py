"""Entry point of ``python -m ik_node``."""

import sys

from ik_node.cli import main

sys.exit(main())

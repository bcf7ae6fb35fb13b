"""``python -m mirascene.cli``: the same as ``mira-scene``."""

import sys

from mirascene.cli.app import main

sys.exit(main())

"""`python -m vprtool ...` runs the CLI (same as the `vprtool` script)."""

import sys

from vprtool.cli import main

sys.exit(main())

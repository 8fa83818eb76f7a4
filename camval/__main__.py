"""``python -m camval``."""

from __future__ import annotations

import sys

from camval.cli import main

sys.exit(main())

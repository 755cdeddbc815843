"""Shared fixtures. Test helpers live in tests/support (never imported by the product)."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

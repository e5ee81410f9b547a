"""Running Textual Pilot tests without a pytest plugin: one terminal size, one bound."""

from __future__ import annotations

import asyncio
import functools

SIZE = (120, 40)


def pilot_test(fn):
    """Run an async Pilot test body with asyncio, bounded at 180 s (a loaded machine is slow)."""
    @functools.wraps(fn)
    def wrapper(*args, **kw):
        asyncio.run(asyncio.wait_for(fn(*args, **kw), timeout=180))
    return wrapper

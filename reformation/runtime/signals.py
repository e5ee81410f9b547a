"""Signals between a run's processes: a child that dies with its launcher."""

from __future__ import annotations

import ctypes
import signal


def die_with_parent() -> None:
    """In a child: get SIGTERM when the launcher dies (Linux prctl PR_SET_PDEATHSIG)."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):
        pass  # not Linux: orderly stop still works, only a SIGKILLed launcher can leak children

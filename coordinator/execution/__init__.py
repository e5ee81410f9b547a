"""PURE execution control: TSWAP over the grid's cells with swept-disc exclusion (docs/execution.md)."""

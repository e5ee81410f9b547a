"""Where the shared benchmark data lies: ``../shared`` beside the checkout (as CI lays it), else /work/shared."""

from pathlib import Path

_BESIDE = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "movingai"
MOVINGAI = _BESIDE if _BESIDE.is_dir() else Path("/work/shared/data/movingai")

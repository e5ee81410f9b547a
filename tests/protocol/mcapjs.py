"""Run the independent TypeScript MCAP reader (@mcap/core) on a file; installs it on first use."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

JS_DIR = Path(__file__).parent / "js"
NPM_TIMEOUT_S = 180


def ensure_installed() -> None:
    """`npm ci` into tests/protocol/js/node_modules unless already there (bounded in time)."""
    if (JS_DIR / "node_modules" / "@mcap" / "core" / "package.json").exists() and \
            (JS_DIR / "node_modules" / "fzstd" / "package.json").exists():
        return
    npm = shutil.which("npm")
    assert npm, "npm is needed to install @mcap/core for the MCAP cross-check (apt install nodejs npm)"
    subprocess.run([npm, "ci", "--no-audit", "--no-fund", "--loglevel=error"], cwd=JS_DIR, check=True,
                   timeout=NPM_TIMEOUT_S, capture_output=True)


def read_with_mcap_core(path: Path, *, stream: bool = False) -> dict:
    node = shutil.which("node")
    assert node, "node is needed for the @mcap/core cross-check"
    ensure_installed()
    args = [node, str(JS_DIR / "check.mjs"), str(path)] + (["--stream"] if stream else [])
    done = subprocess.run(args, cwd=JS_DIR, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)

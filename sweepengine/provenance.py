"""Where a store's numbers come from: the code's git sha and digest, the installed versions.

Recorded in every store's attributes (``runner.store_attrs``, ``search.store_attrs``) and in every
benchmark's JSON, so that a result names the code that made it.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import subprocess
from pathlib import Path


def code_version() -> str:
    """git sha of the checkout holding this package ('+dirty' with local changes), or 'unknown'."""
    root = Path(__file__).resolve().parent.parent
    try:
        sha = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return sha + ("+dirty" if dirty else "")


SOURCE_PACKAGES = ("kernels", "sweepengine")  # the code that produces a store's numbers


def source_digest(root: Path | None = None) -> str:
    """sha256 (16 hex digits) of the simulation code: every ``*.py`` under ``SOURCE_PACKAGES``.

    Identifies the code where git cannot (an exported tree, a copy whose ``.git`` is stale).
    """
    root = Path(__file__).resolve().parent.parent if root is None else Path(root)
    digest = hashlib.sha256()
    for package in SOURCE_PACKAGES:
        for f in sorted((root / package).rglob("*.py")):
            digest.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes())
    return digest.hexdigest()[:16]


def package_version(dist: str) -> str:
    """The installed version of the distribution ``dist``, or 'unknown'."""
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "unknown"

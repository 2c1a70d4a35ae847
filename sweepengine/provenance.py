"""Where a store's numbers come from: the code's git sha and digest, the installed versions.

Recorded in every store's attributes (``runner.store_attrs``, ``search.store_attrs``) and in every
benchmark's JSON, so that a result names the code that made it.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import importlib.util
import subprocess
from pathlib import Path


def checkout_commit(root: Path) -> str | None:
    """git sha of the checkout whose top folder is ``root`` ('+dirty' with local changes), or None
    where ``root`` is no checkout of its own (no git, a copy, or a folder inside some other
    repository, such as a venv in the user's project). Standard library only: setup.py and
    bench/gpu_env.sh run this file on its own (``python3 -P provenance.py ROOT``)."""
    root = Path(root).resolve()
    try:
        top, sha = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "--show-toplevel", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.splitlines()  # lines: a path may hold spaces
        if Path(top).resolve() != root:
            return None
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout.strip()
    except (OSError, ValueError, subprocess.SubprocessError):
        return None
    return sha + ("+dirty" if dirty else "")


def code_version() -> str:
    """git sha of the code ('+dirty' with local changes), or 'unknown': the checkout holding this
    package, or, for a plain install (no checkout of its own), the commit it was built from
    (``BUILD_COMMIT``, written by setup.py)."""
    commit = checkout_commit(Path(__file__).resolve().parent.parent)
    if commit is not None:
        return commit
    built = Path(__file__).resolve().parent / "BUILD_COMMIT"
    return (built.read_text().strip() or "unknown") if built.is_file() else "unknown"


SOURCE_PACKAGES = ("kernels", "sweepengine")  # the code that produces a store's numbers (not analysis/)


def source_files(root: Path | None = None) -> dict[str, Path]:
    """The simulation code's files, keyed by their checkout paths (``kernels/x.py``,
    ``sweepengine/y.py``), from a checkout folder ``root``, or (None) from wherever the running
    package lives. Installed, ``sweepengine.kernels`` and ``sweepengine.analysis`` sit inside the
    package (setup.py maps them); the keys stay the checkout's, so that one code has one digest
    however it is installed."""
    if root is not None:
        root = Path(root)
        return {f.relative_to(root).as_posix(): f for p in SOURCE_PACKAGES for f in (root / p).rglob("*.py")}
    package = Path(__file__).resolve().parent
    spec = importlib.util.find_spec("sweepengine.kernels")
    kernels = Path(next(iter(spec.submodule_search_locations))).resolve()
    files = {f"kernels/{f.relative_to(kernels).as_posix()}": f for f in kernels.rglob("*.py")}
    for f in package.rglob("*.py"):
        rel = f.relative_to(package)
        if rel.parts[0] not in ("kernels", "analysis"):  # the sub-packages an install nests here
            files[f"sweepengine/{rel.as_posix()}"] = f
    return files


def source_digest(root: Path | None = None) -> str:
    """sha256 (16 hex digits) of the simulation code: every ``*.py`` of ``SOURCE_PACKAGES``
    (``source_files``), the same for a checkout, an editable or a plain install.

    Identifies the code where git cannot (an exported tree, a copy whose ``.git`` is stale).
    """
    digest = hashlib.sha256()
    for key, f in sorted(source_files(root).items()):
        digest.update(key.encode() + b"\0" + f.read_bytes())
    return digest.hexdigest()[:16]


def package_version(dist: str) -> str:
    """The installed version of the distribution ``dist``, or 'unknown'."""
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


if __name__ == "__main__":  # the commit of a checkout, for setup.py-free callers: bench/gpu_env.sh
    import sys

    print(checkout_commit(Path(sys.argv[1])) or "")

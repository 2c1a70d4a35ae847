"""Package discovery for the one ``sweepengine`` namespace (all metadata is in pyproject.toml).

The repository keeps ``kernels/`` and ``analysis/`` beside ``sweepengine/``; they install as
``sweepengine.kernels`` and ``sweepengine.analysis``, so no generic top-level names
(``kernels``, ``analysis``) reach a user's environment. Every folder with an ``__init__.py``
under the three roots is found automatically (``tests/test_packaging.py`` checks the wheel).
"""

import subprocess
from pathlib import Path

from setuptools import find_packages, setup
from setuptools.command.build_py import build_py
from setuptools.command.sdist import sdist

HERE = Path(__file__).resolve().parent
ROOTS = {"sweepengine": "sweepengine", "sweepengine.kernels": "kernels", "sweepengine.analysis": "analysis"}

packages = [
    package
    for name, folder in ROOTS.items()
    for package in [name, *(f"{name}.{sub}" for sub in find_packages(where=folder))]
]


def checkout_commit(root: Path) -> str:
    """git sha of the checkout at ``root`` ('+dirty' with local changes), or 'unknown' (not a
    checkout of its own, e.g. a copy inside another repository, or no git)."""
    try:
        top, sha = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "--show-toplevel", "HEAD"],
            capture_output=True, text=True, timeout=10, check=True,
        ).stdout.splitlines()  # fmt: skip
        if Path(top).resolve() != root.resolve():
            return "unknown"
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True, text=True, timeout=10,
        ).stdout.strip()  # fmt: skip
    except (OSError, ValueError, subprocess.SubprocessError):
        return "unknown"
    return sha + ("+dirty" if dirty else "")


def build_commit() -> str:
    """The commit this source tree is: its checkout's, or, in an unpacked sdist (no checkout), the
    BUILD_COMMIT the sdist was made with."""
    commit = checkout_commit(HERE)
    recorded = HERE / "sweepengine" / "BUILD_COMMIT"
    if commit == "unknown" and recorded.is_file():
        commit = recorded.read_text().strip() or "unknown"
    return commit


class BuildPyWithCommit(build_py):
    """build_py that also writes ``sweepengine/BUILD_COMMIT``: the commit a plain (non-editable)
    install was built from, which ``sweepengine.provenance.code_version`` reports where the
    installed package is no git checkout."""

    def run(self) -> None:
        super().run()
        (Path(self.build_lib) / "sweepengine" / "BUILD_COMMIT").write_text(build_commit() + "\n")


class SdistWithCommit(sdist):
    """sdist that records the commit in the archive (``sweepengine/BUILD_COMMIT``), so that a wheel
    built from it (``python -m build``, ``pip install X.tar.gz``) still names its commit."""

    def make_release_tree(self, base_dir, files) -> None:
        super().make_release_tree(base_dir, files)
        target = Path(base_dir) / "sweepengine" / "BUILD_COMMIT"
        target.unlink(missing_ok=True)  # may be a hard link to a source file: never write through it
        target.write_text(build_commit() + "\n")


setup(
    packages=packages,
    package_dir=ROOTS,
    cmdclass={"build_py": BuildPyWithCommit, "sdist": SdistWithCommit},
)

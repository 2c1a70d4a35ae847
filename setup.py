"""Package discovery for the one ``sweepengine`` namespace (all metadata is in pyproject.toml).

The repository keeps ``kernels/`` and ``analysis/`` beside ``sweepengine/``; they install as
``sweepengine.kernels`` and ``sweepengine.analysis``, so no generic top-level names
(``kernels``, ``analysis``) reach a user's environment. Every folder with an ``__init__.py``
under the three roots is found automatically (``tests/test_packaging.py`` checks the wheel).
"""

import importlib.util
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


def _provenance():
    """sweepengine/provenance.py loaded on its own (standard library only): the package itself
    cannot be imported here, before its dependencies are installed."""
    spec = importlib.util.spec_from_file_location("_sweepengine_provenance", HERE / "sweepengine" / "provenance.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def build_commit() -> str:
    """The commit this source tree is: its checkout's, or, in an unpacked sdist (no checkout), the
    BUILD_COMMIT the sdist was made with."""
    commit = _provenance().checkout_commit(HERE)
    recorded = HERE / "sweepengine" / "BUILD_COMMIT"
    if commit is None and recorded.is_file():
        commit = recorded.read_text().strip() or None
    return commit or "unknown"


class BuildPyWithCommit(build_py):
    """build_py that also writes ``sweepengine/BUILD_COMMIT``: the commit a plain (non-editable)
    install was built from, which ``sweepengine.provenance.code_version`` reports where the
    installed package is no git checkout."""

    def run(self) -> None:
        super().run()
        if getattr(self, "editable_mode", False):  # pip install -e: the checkout itself is imported,
            return  # and provenance reads its git commit (nothing is built into build_lib)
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

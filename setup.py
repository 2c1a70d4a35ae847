"""Package discovery for the one ``sweepengine`` namespace (all metadata is in pyproject.toml).

The repository keeps ``kernels/`` and ``analysis/`` beside ``sweepengine/``; they install as
``sweepengine.kernels`` and ``sweepengine.analysis``, so no generic top-level names
(``kernels``, ``analysis``) reach a user's environment. Every folder with an ``__init__.py``
under the three roots is found automatically (``tests/test_packaging.py`` checks the wheel).
"""

from setuptools import find_packages, setup

ROOTS = {"sweepengine": "sweepengine", "sweepengine.kernels": "kernels", "sweepengine.analysis": "analysis"}

packages = [
    package
    for name, folder in ROOTS.items()
    for package in [name, *(f"{name}.{sub}" for sub in find_packages(where=folder))]
]

setup(packages=packages, package_dir=ROOTS)

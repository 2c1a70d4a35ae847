"""The install itself: one namespace, a wheel that holds it, a CLI that stays light, a self-contained repo.

Everything here runs the installed package the way a user does: in subprocesses, from directories
other than the checkout, without PYTHONPATH.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import re
import shutil
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest
from conftest import TINY_CAMPAIGN

REPO = Path(__file__).resolve().parents[1]

# Built from pieces so that this file does not match its own patterns.
_SLASH = "/"
OUTSIDE_PATTERNS: dict[str, re.Pattern[str]] = {
    "parent shared folder": re.compile(re.escape(".." + _SLASH + "shared")),
    "work tree root": re.compile(re.escape(_SLASH + "work" + _SLASH)),
    "design notes": re.compile(re.escape("shared" + _SLASH + "design")),
    "GPU kit": re.compile(re.escape("shared" + _SLASH + "gpu")),
    "home directory (tilde)": re.compile(r"(?<![\w~])" + re.escape("~" + _SLASH)),
    "absolute home path": re.compile(re.escape(_SLASH) + r"(?:home|Users)" + re.escape(_SLASH) + r"[A-Za-z_]"),
    "root's home": re.compile(re.escape(_SLASH + "root" + _SLASH)),
}

SHADOW = 'raise ImportError("the user\'s own {name}/ folder was imported instead of sweepengine.{name}")\n'


def _env() -> dict[str, str]:
    """The environment of a user's shell: no PYTHONPATH, nothing pointing into the checkout."""
    return {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP")}


def _sweepengine(*args: str, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "sweepengine", *args],
        cwd=cwd,
        env=_env(),
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def _python(code: str, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", code], cwd=cwd, env=_env(), capture_output=True, text=True, timeout=timeout
    )


# ---------------------------------------------------------------------------------------------
# the repository explains itself
# ---------------------------------------------------------------------------------------------


def outside_references(text: str) -> list[str]:
    """Names of the outside-path patterns that ``text`` matches."""
    return [name for name, pattern in OUTSIDE_PATTERNS.items() if pattern.search(text)]


def test_outside_path_patterns_catch_what_they_should() -> None:
    s = _SLASH
    assert outside_references("see .." + s + "shared" + s + "design" + s + "physics.md") == [
        "parent shared folder",
        "design notes",
    ]
    assert outside_references("cd " + s + "work" + s + "main") == ["work tree root"]
    assert outside_references("kit: shared" + s + "gpu" + s + "README.md") == ["GPU kit"]
    assert outside_references("source ~" + s + "venvs" + s + "x") == ["home directory (tilde)"]
    assert outside_references(s + "home" + s + "alice" + s + "x.py") == ["absolute home path"]
    assert outside_references(s + "root" + s + ".cache") == ["root's home"]
    for fine in ("docs/physics.md §4", "../README.md", "~2 min", "sweepengine/shared.py", "a/workbench/"):
        assert outside_references(fine) == [], fine


def test_no_tracked_file_refers_to_a_path_outside_the_repository() -> None:
    if not (REPO / ".git").exists():
        pytest.skip("not a git checkout")
    # tracked files, and new ones not yet added (unless git ignores them)
    listing = ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"]
    names = subprocess.run(listing, cwd=REPO, capture_output=True, check=True).stdout
    files = sorted({n for n in names.decode().split("\0") if n})
    assert "docs/physics.md" in files and "tests/test_packaging.py" in files
    found = []
    for name in files:
        path = REPO / name
        if not path.is_file():
            continue
        data = path.read_bytes()
        if b"\0" in data[:8192]:  # binary (figures, bags, npz)
            continue
        for number, line in enumerate(data.decode(errors="replace").splitlines(), 1):
            for what in outside_references(line):
                found.append(f"{name}:{number}: {what}: {line.strip()[:100]}")
    assert not found, "references to paths outside the repository:\n" + "\n".join(found)


def test_docstring_citations_name_existing_sections() -> None:
    text = (REPO / "docs" / "physics.md").read_text()
    sections = set(re.findall(r"^## §(\d+) ", text, flags=re.M))
    assert sections == {str(k) for k in range(1, 11)}
    cited = set()
    for folder in ("sweepengine", "kernels", "analysis"):
        for path in (REPO / folder).rglob("*.py"):
            for group in re.findall(r"docs/physics\.md ((?:§\d+(?:[–,-]\s*§?\d+)*))", path.read_text()):
                cited |= set(re.findall(r"\d+", group))
    assert cited and cited <= sections, f"cited sections without a heading: {sorted(cited - sections)}"


# ---------------------------------------------------------------------------------------------
# one namespace: a user's kernels/ and analysis/ cannot shadow the engine
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def shadowed_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, subprocess.CompletedProcess[str], float]:
    """A tiny campaign run from a folder that holds its own kernels/ and analysis/ packages."""
    work = tmp_path_factory.mktemp("user")
    for name in ("kernels", "analysis"):
        (work / name).mkdir()
        (work / name / "__init__.py").write_text(SHADOW.format(name=name))
    (work / "tiny.toml").write_text(TINY_CAMPAIGN)
    start = time.perf_counter()
    run = _sweepengine("run", "tiny.toml", "--store", "tiny.zarr", "--no-progress", cwd=work)
    return work, run, time.perf_counter() - start


def test_the_shadowing_folders_would_be_imported(shadowed_run) -> None:
    work, _, _ = shadowed_run
    for name in ("kernels", "analysis"):
        probe = _python(f"import {name}", cwd=work)
        assert probe.returncode != 0 and f"user's own {name}/ folder" in probe.stderr


def test_campaign_runs_beside_a_users_kernels_and_analysis_folders(shadowed_run) -> None:
    work, run, _ = shadowed_run
    assert run.returncode == 0, run.stderr
    status = _sweepengine("status", "tiny.zarr", cwd=work)
    assert status.returncode == 0, status.stderr
    assert "cells done: 2 / 2" in status.stdout and "ETA: done" in status.stdout


def test_cpu_run_prints_no_cuda_driver_line(shadowed_run, tmp_path: Path) -> None:
    probe = _python("import warp as wp; wp.config.quiet = True; wp.init(); print(wp.get_cuda_device_count())", tmp_path)
    assert probe.returncode == 0, probe.stderr
    if int(probe.stdout.split()[-1]) > 0:
        pytest.skip("Warp sees a CUDA device: there is no driver warning to hide")
    if "CUDA driver" not in probe.stderr:
        pytest.skip("Warp's own start-up prints no CUDA driver line here")
    _, run, _ = shadowed_run
    assert run.returncode == 0, run.stderr
    assert "CUDA driver" not in run.stderr, run.stderr


# ---------------------------------------------------------------------------------------------
# the CLI: light imports, --version, one error prefix, logging levels
# ---------------------------------------------------------------------------------------------

_LIGHT = """\
import json, sys
from sweepengine.cli import main
codes = {}
try:
    main(["--help"])
except SystemExit as exc:
    codes["help"] = exc.code
codes["status"] = main(["status", "missing.zarr"])
codes["dry_run"] = main(["run", "--dry-run", "--store", "x.zarr"])
heavy = ("scipy", "matplotlib", "sweepengine.analysis")
def loaded():
    return sorted({h for h in heavy for m in sys.modules if m == h or m.startswith(h + ".")})
before = loaded()
import sweepengine.analysis.replay  # the check must see what it looks for
print(json.dumps({"codes": codes, "loaded": before, "control": loaded()}))
"""


def test_run_status_and_help_import_no_analysis_layer(tmp_path: Path) -> None:
    probe = _python(_LIGHT, tmp_path)
    assert probe.returncode == 0, probe.stderr
    out = json.loads(probe.stdout.strip().splitlines()[-1])
    assert out["codes"] == {"help": 0, "status": 2, "dry_run": 0}
    assert out["loaded"] == []
    assert out["control"] == ["scipy", "sweepengine.analysis"]
    assert not (tmp_path / "x.zarr").exists()  # a dry run stores nothing


def test_version_is_the_installed_distributions(tmp_path: Path) -> None:
    expected = f"sweepengine {importlib.metadata.version('sweepengine')}"
    script = Path(sys.executable).with_name("sweepengine")
    runs = [_sweepengine("--version", cwd=tmp_path)]
    if script.exists():  # the console script pip installed
        runs.append(
            subprocess.run([str(script), "--version"], cwd=tmp_path, env=_env(), capture_output=True, text=True)
        )
    for run in runs:
        assert run.returncode == 0, run.stderr
        assert run.stdout.strip() == expected


def test_errors_have_one_prefix_and_exit_2_whatever_the_verbosity(tmp_path: Path) -> None:
    for flags in ((), ("-q",), ("-v",)):
        run = _sweepengine(*flags, "status", "missing.zarr", cwd=tmp_path)
        assert run.returncode == 2
        assert run.stdout == ""
        lines = run.stderr.splitlines()
        assert len(lines) == 1 and lines[0].startswith("sweepengine: error: ") and "missing.zarr" in lines[0]
    usage = _sweepengine("-q", "run", cwd=tmp_path)  # argparse's own errors: --store is required
    assert usage.returncode == 2
    assert usage.stderr.splitlines()[-1].startswith("sweepengine: error: ") and "--store" in usage.stderr
    bad = tmp_path / "bad.toml"
    bad.write_text(TINY_CAMPAIGN.replace("lam = [0.5, 3.0]", "lam = []"))
    run = _sweepengine("run", str(bad), "--store", "y.zarr", cwd=tmp_path)
    assert run.returncode == 2 and run.stderr.startswith("sweepengine: error: ") and "[grid].lam" in run.stderr
    assert not (tmp_path / "y.zarr").exists()


_LEVELS = """\
import logging, sys
from sweepengine.cli import main
rc = main(sys.argv[1:] + ["status", "missing.zarr"])
child = logging.getLogger("sweepengine.runner")  # modules log through children of "sweepengine"
child.debug("a debug line")
child.info("an info line")
child.warning("a warning line")
sys.exit(rc)
"""


@pytest.mark.parametrize(
    ("flags", "shown", "hidden"),
    [
        ((), ["an info line", "a warning line"], ["a debug line"]),
        (("-q",), ["a warning line"], ["an info line", "a debug line"]),
        (("-v",), ["a debug line", "an info line", "a warning line"], []),
    ],
    ids=["default", "quiet", "verbose"],
)
def test_verbosity_flags_set_the_logging_level(tmp_path: Path, flags, shown, hidden) -> None:
    run = subprocess.run(
        [sys.executable, "-c", _LEVELS, *flags], cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=120
    )
    assert run.returncode == 2
    lines = run.stderr.splitlines()
    assert lines[0].startswith("sweepengine: error: ")
    for text in shown:
        prefix = "sweepengine: warning: " if "warning" in text else "sweepengine: "
        assert prefix + text in lines
    for text in hidden:
        assert not any(text in line for line in lines)


# ---------------------------------------------------------------------------------------------
# the wheel holds the one namespace
# ---------------------------------------------------------------------------------------------


def _tracked_copy(tmp_path: Path) -> tuple[Path, str]:
    """A fresh git checkout of the tracked files as they are in the working tree (one commit), and
    its sha: what a user's clone holds, without build/ or other untracked leftovers."""
    if not (REPO / ".git").exists():
        pytest.skip("not a git checkout")
    src = tmp_path / "src"
    names = subprocess.run(["git", "ls-files", "-z"], cwd=REPO, capture_output=True, check=True).stdout
    for name in filter(None, names.decode().split("\0")):
        if (REPO / name).is_file():
            (src / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / name, src / name)
    git = ["git", "-C", str(src), "-c", "user.name=test", "-c", "user.email=test@example.org"]
    for args in (["init", "-q"], ["add", "-A"], ["commit", "-q", "-m", "copy"]):
        subprocess.run(git + args, check=True, capture_output=True)
    sha = subprocess.run(git + ["rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
    return src, sha


def test_wheel_holds_the_sweepengine_namespace_only(tmp_path: Path) -> None:
    src, sha = _tracked_copy(tmp_path)  # a stale build/ folder cannot leak into the wheel
    out = tmp_path / "wheels"
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out), str(src)],
        cwd=tmp_path,
        env=_env(),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert build.returncode == 0, build.stderr[-3000:]
    (wheel,) = out.glob("sweepengine-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    for needed in (
        "sweepengine/cli.py",
        "sweepengine/kernels/collide.py",
        "sweepengine/kernels/runtime.py",
        "sweepengine/analysis/classify.py",
        "sweepengine/analysis/replay/readers.py",
    ):
        assert needed in names
    tops = {n.split("/")[0] for n in names}
    assert tops == {"sweepengine", f"sweepengine-{importlib.metadata.version('sweepengine')}.dist-info"}, tops
    assert not [n for n in names if n.startswith(("kernels/", "analysis/"))]
    # the commit it was built from, for code_version where the install is no checkout
    assert zipfile.ZipFile(wheel).read("sweepengine/BUILD_COMMIT").decode().strip() == sha


def test_a_wheel_built_from_the_sdist_still_names_its_commit(tmp_path: Path) -> None:
    """``python setup.py sdist`` records the commit in the archive; a wheel built from the
    unpacked archive (no checkout there) carries it, with the whole namespace."""
    src, sha = _tracked_copy(tmp_path)
    dist = tmp_path / "dist"
    made = subprocess.run([sys.executable, "setup.py", "-q", "sdist", "-d", str(dist)], cwd=src, env=_env(),
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert made.returncode == 0, made.stderr[-3000:]
    (archive,) = dist.glob("sweepengine-*.tar.gz")
    wheels = tmp_path / "wheels"
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(wheels), str(archive)],
                           cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=600)  # fmt: skip
    assert build.returncode == 0, build.stderr[-3000:]
    (wheel,) = wheels.glob("sweepengine-*.whl")
    with zipfile.ZipFile(wheel) as z:
        assert z.read("sweepengine/BUILD_COMMIT").decode().strip() == sha
        assert {"sweepengine/kernels/collide.py", "sweepengine/analysis/classify.py"} <= set(z.namelist())
    assert not (src / "sweepengine" / "BUILD_COMMIT").exists()  # the checkout itself is left as it was


# ----------------------------------------------------------------------------------------------
# layers import downward only: kernels -> core -> analysis -> CLI (every import, lazy ones too)


def _imported_modules(path: Path) -> set[str]:
    import ast

    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names |= {node.module} | {f"{node.module}.{a.name}" for a in node.names}
    return {n for n in names if n == "sweepengine" or n.startswith("sweepengine.")}


def test_layers_import_downward_only() -> None:
    root = Path(__file__).resolve().parent.parent
    upward = []
    for path in sorted((root / "kernels").glob("*.py")):
        upward += [(path.name, m) for m in _imported_modules(path) if not m.startswith("sweepengine.kernels")]
    for path in sorted((root / "sweepengine").glob("*.py")):
        if path.name in ("cli.py", "__main__.py"):
            continue
        bad = ("sweepengine.analysis", "sweepengine.cli", "sweepengine.__main__")
        upward += [(path.name, m) for m in _imported_modules(path) if m.startswith(bad)]
    for path in sorted((root / "analysis").rglob("*.py")):
        upward += [(path.name, m) for m in _imported_modules(path) if m.startswith(("sweepengine.cli",))]
    assert not upward, f"upward imports: {upward}"


def test_quiet_run_draws_no_progress_bar(tmp_path: Path) -> None:
    """`-q` means only warnings and errors: the progress bar that a plain run draws is gone too."""
    (tmp_path / "tiny.toml").write_text(TINY_CAMPAIGN)
    plain = _sweepengine("run", "tiny.toml", "--store", "plain.zarr", cwd=tmp_path)
    quiet = _sweepengine("-q", "run", "tiny.toml", "--store", "quiet.zarr", cwd=tmp_path)
    assert plain.returncode == 0 and quiet.returncode == 0, plain.stderr + quiet.stderr
    assert "pair/s" in plain.stderr  # the bar (tqdm, on stderr)
    assert quiet.stderr == "" and quiet.stdout == ""

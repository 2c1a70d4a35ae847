"""Plot a benchmark JSON (sweepengine.bench): pair interactions/s vs agents per system.

    python bench/plot_results.py bench/results/NAME.json [more.json ...]  ->  NAME.png beside each

One line per implementation, its best batch size / block shape at each system size; the
fused kernel's default launch shape and the tuning sweep are both in the JSON.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def plot(path: Path) -> Path:
    report = json.loads(path.read_text())
    env = report["environment"]
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    sizes: set[int] = set()
    for impl, row in sorted(report["summary"].items()):
        m = sorted(int(k) for k in row)
        sizes.update(m)
        ax.plot(m, [row[str(k)] for k in m], marker="o", label=impl)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xticks(sorted(sizes), [str(k) for k in sorted(sizes)])
    ax.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
    ax.set_xlabel("agents per system (two swarms)")
    ax.set_ylabel("directed pair interactions / s (best over S)")
    ax.set_title(f"{env['device_name']} ({env['device']}), warp {env['warp']}", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    png = path.with_suffix(".png")
    fig.savefig(png, dpi=120)
    plt.close(fig)
    return png


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit("usage: python bench/plot_results.py RESULT.json [...]")
    for arg in sys.argv[1:]:
        print(f"wrote {plot(Path(arg))}")

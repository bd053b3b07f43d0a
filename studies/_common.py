"""Helpers shared by the study scripts: arguments, Markdown tables, figure saving."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def parse_args(description: str, default_out: Path) -> argparse.Namespace:
    """``--quick`` (a smaller run) and ``--out DIR`` (default: the study's own folder)."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--quick", action="store_true", help="a smaller, faster run")
    ap.add_argument("--out", type=Path, default=default_out, help="output folder")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    return args


def md_table(header, rows) -> str:
    """A Markdown table from a header and rows of already formatted cells."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def command_line(script: str, quick: bool) -> str:
    """The command that reproduces a result, as written into it."""
    return f"python studies/{script}" + (" --quick" if quick else "")


def write(path: Path, text: str) -> None:
    path.write_text(text, encoding="utf-8")
    print(f"wrote {path}", file=sys.stderr)


def pyplot():
    """matplotlib's pyplot on the Agg backend, or None when matplotlib is not installed."""
    try:
        import matplotlib
    except ImportError:
        return None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: Path) -> str:
    """Save and close ``fig``; returns the Markdown line that shows it."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return f"![{path.stem}]({path.name})"


NO_FIGURES = "(matplotlib is not installed: no figures)"

"""Figures written as PNG files: matplotlib on its non-interactive Agg backend (no display needed)."""

from __future__ import annotations

import os
from pathlib import Path


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend (imported on first use: matplotlib is slow to load)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path, dpi=None) -> Path:
    """Lay out ``fig``, write it to ``path`` (parent directories created; ``dpi`` default: the
    figure's), close it and return the path.

    The format is the file's ending (``.png`` when it has none: ``path`` is then the name without
    one, never silently extended). Written to a temporary file beside ``path`` and renamed, so a
    failure or a kill never leaves half a picture.
    """
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fmt = path.suffix[1:].lower() or "png"
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        fig.savefig(tmp, format=fmt, **({} if dpi is None else {"dpi": dpi}))
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
        pyplot().close(fig)
    return path

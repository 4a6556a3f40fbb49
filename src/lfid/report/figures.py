"""Saving matplotlib figures the same way for every PNG lfid writes."""

from __future__ import annotations

from pathlib import Path


def save_figure(figure, title: str, out_png: Path) -> Path:
    """Title, tight layout, write ``out_png`` (folders made), close; returns the path."""
    import matplotlib.pyplot as plt

    figure.suptitle(title, fontsize=8)
    figure.tight_layout()
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out_png, dpi=110)
    plt.close(figure)
    return out_png

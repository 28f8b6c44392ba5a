"""Figure helpers shared by every plot module (Agg backend, PNG bytes, atomic saves)."""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless everywhere: tests, CI, clusters

import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from workbench.io import atomic_write_bytes  # noqa: E402

__all__ = ["Figure", "new_axes", "png_bytes", "save_png", "thumbnail_png", "close"]

#: Resolution of every saved figure (dots per inch).
DPI = 120


def new_axes(ax=None, *, nrows: int = 1, ncols: int = 1, figsize=(6.4, 4.0), **kwargs):
    """Return ``(fig, ax)``: the given axes' figure, or a new figure.

    Parameters
    ----------
    ax : matplotlib Axes or array of Axes, optional
        Draw into these instead of a new figure.
    """
    if ax is not None:
        first = ax.flat[0] if hasattr(ax, "flat") else ax
        return first.figure, ax
    fig, axes = plt.subplots(nrows, ncols, figsize=figsize, **kwargs)
    return fig, axes


def png_bytes(fig: Figure, *, dpi: int = DPI) -> bytes:
    """Render ``fig`` to PNG bytes."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    return buf.getvalue()


def save_png(fig: Figure, path: str | Path, *, dpi: int = DPI) -> bytes:
    """Save ``fig`` atomically as PNG; return the bytes written."""
    data = png_bytes(fig, dpi=dpi)
    atomic_write_bytes(path, data)
    return data


def close(fig: Figure) -> None:
    """Release a figure's memory."""
    plt.close(fig)


#: Width of the report's figure thumbnails, pixels.
THUMBNAIL_WIDTH = 240


def thumbnail_png(data: bytes, *, width: int = THUMBNAIL_WIDTH) -> bytes:
    """A downscaled copy (``width`` pixels wide, aspect kept) of the PNG ``data``."""
    import matplotlib.image as mpimg

    image = mpimg.imread(io.BytesIO(data), format="png")
    h, w = image.shape[:2]
    height = max(1, round(width * h / w))
    fig = Figure(figsize=(width / 100, height / 100), dpi=100)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.imshow(image, interpolation="antialiased", aspect="auto")
    ax.set_axis_off()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return buf.getvalue()

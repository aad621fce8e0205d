r"""Matplotlib set up so that drawing a plot cannot fail on the user's environment or names.

Every plot of the package is drawn on the Agg backend (files only, no window), whatever
``MPLBACKEND`` says: a run on a server has no display, and a plot must not depend on one.
Matplotlib validates ``MPLBACKEND`` when it is first imported and raises on a value it
does not know (``MPLBACKEND=bogus``), which lost a finished run's plots; :func:`pyplot`
imports it with the variable set aside, then restores it, and says in one line on stderr
that an unknown backend was ignored.

Names the user chose (scene, obstacle and task names, labels) are drawn as plain text:
matplotlib reads text between two ``$`` as mathtext and raises on a name such as
``x $\frac{1}{$ y``, which the scene reader rightly accepts, at every draw (feedback,
``--resume``, inspect). :func:`plain_text` turns mathtext and TeX off on every text of a
figure but its tick labels (numbers from matplotlib's own formatters, which may use
mathtext on log axes), and :func:`style` keeps a ``text.usetex`` from a ``matplotlibrc``
out of the package's figures. Glyphs the font lacks (emoji, CJK) are drawn as boxes, and
matplotlib's warning about each is kept off stderr, where a run prints its one-line notes.
"""

from __future__ import annotations

import contextlib
import os
import sys
import warnings
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # matplotlib is imported late, with MPLBACKEND set aside (below)
    from matplotlib.typing import RcKeyType

__all__ = ["pyplot", "plain_text", "style", "quiet_glyphs"]

#: what matplotlib is told while the package draws (``rc_context``)
_RC: dict[RcKeyType, Any] = {"text.usetex": False, "svg.fonttype": "none"}


def _import_matplotlib() -> Any:
    """Import matplotlib with ``MPLBACKEND`` set aside; note once on stderr if its value is unknown."""
    value = os.environ.pop("MPLBACKEND", None)
    try:
        import matplotlib
    finally:
        if value is not None:
            os.environ["MPLBACKEND"] = value
    if value:
        from matplotlib import rcsetup

        try:
            rcsetup.validate_backend(value)
        except ValueError:
            print(
                f"negfb: note: MPLBACKEND={ascii(value)} is not a matplotlib backend; ignored, plots are "
                "drawn with Agg",
                file=sys.stderr,
            )
    return matplotlib


def pyplot() -> Any:
    """Return ``matplotlib.pyplot`` on the Agg backend, whatever ``MPLBACKEND`` holds.

    Matplotlib imported here for the first time cannot fail on an unknown ``MPLBACKEND``
    (see the module docstring); Agg is selected either way, as every plot of the package
    is a file.
    """
    matplotlib = sys.modules.get("matplotlib") or _import_matplotlib()
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _tick_texts(fig: Any) -> set[int]:
    """The ids of ``fig``'s tick labels and axis offset texts (matplotlib's own numbers)."""
    ids: set[int] = set()
    for ax in fig.axes:
        for axis in ax._axis_map.values():  # x, y (and z on 3-D axes)
            ids.add(id(axis.offsetText))
            for tick in [*axis.majorTicks, *axis.minorTicks]:
                ids.update((id(tick.label1), id(tick.label2)))
    return ids


def plain_text(fig: Any) -> Any:
    """Draw every text of ``fig`` but its tick labels as plain text: no mathtext, no TeX.

    Titles, axis labels, legend entries and annotations may hold names the user chose; a
    ``$`` in them is then drawn as a ``$``. Returns ``fig``.
    """
    from matplotlib.text import Text

    ticks = _tick_texts(fig)
    for text in fig.findobj(Text):
        if id(text) not in ticks:
            text.set_parse_math(False)
            text.set_usetex(False)
    return fig


@contextlib.contextmanager
def quiet_glyphs() -> Iterator[None]:
    """Keep matplotlib's "Glyph ... missing from font" warnings off stderr (the glyph is a box)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"Glyph \d+ .*missing from", category=UserWarning)
        warnings.filterwarnings(
            "ignore", message=r"Matplotlib currently does not support", category=UserWarning
        )
        yield


@contextlib.contextmanager
def style() -> Iterator[Any]:
    """Draw a figure of the package: Agg, no TeX, missing glyphs quiet; yields ``pyplot``."""
    plt = pyplot()
    import matplotlib

    with matplotlib.rc_context(_RC), quiet_glyphs():
        yield plt

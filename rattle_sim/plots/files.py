"""Writing matplotlib figures to files: the one place that saves a figure."""

from pathlib import Path
from typing import Union

from matplotlib.figure import Figure

from rattle_sim.errors import OutputError

__all__ = ['save_figure']


def save_figure(fig: Figure, path: Union[str, Path]) -> Path:
    """Write ``fig`` to ``path`` (its format from the suffix), creating the folder.

    :return: the path written
    :raises OutputError: if the folder or the file cannot be written (one line, naming both
        the path and the reason)
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path)
    except OSError as exc:
        msg = f'cannot write the figure {str(path)!r}: {exc.strerror or exc}'
        raise OutputError(msg) from None
    return path

"""Progress bars through ``tqdm.auto``: a widget in Jupyter, a bar on a terminal, nothing when piped.

Every long call (:func:`delaysync.simulate`, :func:`delaysync.run_sweep`) takes ``progress``: a
callable ``progress(done, total)`` (the callback API, unchanged), or ``True`` for a bar drawn by
:mod:`tqdm.auto`, which picks the notebook widget inside Jupyter and a text bar on a terminal and
draws nothing when its stream is not a terminal (``disable=None``). tqdm is optional (the extra
``progress``): without it ``progress=True`` warns once and runs without a bar.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable

from .errors import DelaysyncError

__all__ = ["TqdmProgress", "as_callback"]


class TqdmProgress:
    """A ``progress(done, total)`` callback that drives one ``tqdm.auto`` bar; closed when done ≥ total.

    Parameters
    ----------
    desc : str
        The bar's label ("steps", "trials").
    disable : bool or None
        ``None`` (tqdm's rule): no bar when the output stream is not a terminal (Jupyter excepted).
    """

    def __init__(self, desc: str, disable: bool | None = None):
        from tqdm.auto import tqdm

        self._tqdm, self._desc, self._disable, self.bar = tqdm, desc, disable, None

    def __call__(self, done: int, total: int) -> None:
        if self.bar is None:
            unit = self._desc[:-1] or "it"
            self.bar = self._tqdm(total=int(total), desc=self._desc, unit=unit, disable=self._disable)
        self.bar.update(max(0, int(done) - self.bar.n))
        if done >= total:
            self.close()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def as_callback(progress, desc: str) -> Callable[[int, int], None] | None:
    """The ``progress`` argument as a callback: a callable as given, ``True`` a tqdm bar, else None.

    Parameters
    ----------
    progress : callable, bool or None
    desc : str
        The bar's label.
    """
    if progress is None or progress is False:
        return None
    if callable(progress):
        return progress
    if progress is True:
        try:
            return TqdmProgress(desc)
        except ImportError:
            warnings.warn(
                "progress=True draws its bar with tqdm: pip install 'delaysync[progress]'", UserWarning, stacklevel=3
            )
            return None
    raise DelaysyncError(f"progress must be a callable, True or None; got {type(progress).__name__}")

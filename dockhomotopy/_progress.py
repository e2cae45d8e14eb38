"""Progress bars of long runs (`solve`'s paths, `sweep`'s values), driven from Python.

The tracker reports how many paths have finished between its compiled calls (the batch
returns to the host about every quarter of a second: `_homotopy/_batch.py`); nothing is
called back from inside a compiled program, which JAX would then never keep in its
persistent compile cache. A bar says "compiling …" until the first compiled call returns,
and times the work from there, so that its first estimate does not count the compile as
work.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterable, Iterator

COMPILING = "compiling …"


class CompileFirstBar:
    """A tqdm bar (tqdm's auto front end: the terminal's on stderr, the notebook's in
    Jupyter) whose rate and time left are measured from its first `update` on.

    **Arguments:**

    - `total`: how many items (paths, parameter values).
    - `desc`: what is counted, e.g. "tracking paths".
    - `unit`: tqdm's unit, e.g. "path".
    - `done`: items already done before the bar (a resumed sweep).
    - `then`: what comes after the last item (e.g. "end game …"): once all are done the
        bar says so and closes, so that its time and rate are those of the items.
    - `disable`: show nothing (every method does nothing).
    """

    def __init__(
        self,
        total: int,
        desc: str,
        unit: str,
        done: int = 0,
        then: str | None = None,
        disable: bool = False,
    ):
        from tqdm.auto import tqdm

        self._desc, self._then = desc, then
        self._timing = disable  # a disabled bar never starts its clock
        self._bar = tqdm(
            total=total, desc=f"{desc}: {COMPILING}", unit=unit, initial=done, disable=disable
        )

    def closing(self, items: Iterable) -> Iterator:
        """The `items`, one by one; the bar is closed when they end or the loop over them
        stops (an exception, a Ctrl-C), as a tqdm iterator's is."""
        try:
            yield from items
        finally:
            self.close()

    def update(self, done: int) -> None:
        """Shows `done` items finished. The first call starts the clock: the items done by
        then (and the time they took, compile included) are not counted in the rate."""
        bar = self._bar
        if bar.disable:
            return
        if not self._timing:
            self._timing = True
            now = time.time()
            bar.set_description_str(self._desc, refresh=False)
            bar.n = bar.last_print_n = bar.initial = done
            bar.start_t = bar.last_print_t = now
            bar.refresh()
        elif done > bar.n:
            bar.update(done - bar.n)
        if bar.total is not None and done >= bar.total:
            if self._then:
                bar.set_description_str(f"{self._desc}; {self._then}", refresh=False)
            bar.close()

    def set_postfix(self, **kwargs) -> None:
        """Shows `key=value` after the bar from its next update on."""
        if not self._bar.disable:
            self._bar.set_postfix(refresh=False, **kwargs)

    def close(self) -> None:
        self._bar.close()


def check_progress(progress) -> None:
    """Raises a one-line `ValueError` unless `progress` is True, False, None or a
    function."""
    if not (progress is None or isinstance(progress, bool) or callable(progress)):
        raise ValueError(f"progress must be True, False or a function, got {progress!r}")


@contextlib.contextmanager
def path_progress(
    progress: bool | Callable[[int, int], None] | None, total: int
) -> Iterator[Callable[[int, int], None] | None]:
    """What `track_batch(progress=...)` gets for `solve(progress=...)`.

    **Arguments:**

    - `progress`: False/None (no report), True (a `CompileFirstBar` of paths), or a
        function `(finished, total) -> None`, passed on as it is.
    - `total`: the number of paths.

    **Yields:** None or a function `(finished, total) -> None`; a bar is closed on exit.
    """
    if progress is None or progress is False:
        yield None
        return
    check_progress(progress)
    if progress is not True:
        yield progress
        return
    bar = CompileFirstBar(total, "tracking paths", "path", then="end game …")
    try:
        # The batch reports first when its first compiled call returns: the compile is over.
        yield lambda finished, total: bar.update(finished)
    finally:
        bar.close()

"""How much memory a batch takes, how much there is, and what cannot fit.

`track_batch` keeps the tracker's state of every lane of the part it is tracking, and the
result of every lane. Most of a lane's peak is the end game's Jacobians of every lane at
once; `lane_bytes` bounds it from above (`benchmarks/README.md`, "Tracker options", has the
measured peaks). A batch larger than what fits in a quarter of the available memory is
tracked in consecutive parts (the same result, lane for lane), and one whose results alone
would not fit is refused before any work."""

from __future__ import annotations

import os

# Anchors tracked at once by default, whatever the memory: more do not run faster (the
# pool is 64 wide), and a part of 65536 lanes of Example 1 peaks at about 0.6 GB.
DEFAULT_MAX_LANES = 65536


def available_bytes() -> int:
    """Memory available to a new allocation (Linux: MemAvailable; else free pages)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, AttributeError):
        return 2**34  # unknown: assume 16 GiB


def lane_bytes(n: int, record: int = 0) -> int:
    """An upper estimate of the peak memory per lane while a batch is tracked."""
    n1 = n + 1
    return 8 * (4 * n1 * n1 + 60 * n1 + 200) + 16 * record * (n + 2)


def result_bytes(n: int, record: int = 0) -> int:
    """The memory per lane of a `TrackResult` (and its anchor), its final tracker state
    (three curve points and the corrector, about 9 (n + 1) + 20 numbers) included."""
    return 8 * (2 * n + 12) + 8 * (9 * (n + 1) + 20) + 8 * record * (n + 2)


def _size(num_bytes: float) -> str:
    return f"{num_bytes / 1e9:.3g} GB" if num_bytes >= 1e8 else f"{num_bytes / 1e6:.3g} MB"


def check_fits(num: int, n: int, record: int = 0, *, extra_per_lane: int = 0, what="batch"):
    """Raises a one-line `ValueError` when the results of `num` lanes (plus
    `extra_per_lane` bytes each) would take more than 80% of the available memory."""
    need = num * (result_bytes(n, record) + extra_per_lane)
    have = available_bytes()
    if need > 0.8 * have:
        raise ValueError(
            f"{what} of {num} anchors with {n} unknowns needs about {_size(need)} for its "
            f"results alone, more than the {_size(have)} of memory available: track fewer "
            "anchors at a time"
        )


def default_max_lanes(n: int, record: int = 0) -> int:
    """Lanes tracked at once: `DEFAULT_MAX_LANES`, or fewer to stay within a quarter of
    the available memory (at least 64, one pool)."""
    fit = available_bytes() // (4 * lane_bytes(n, record))
    return int(max(64, min(DEFAULT_MAX_LANES, fit)))

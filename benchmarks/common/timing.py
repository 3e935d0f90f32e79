"""Timing helpers for benchmarks: median of repeated calls, interleaved for fair ratios."""

from __future__ import annotations

import time
from collections.abc import Callable


def median_ms(fn: Callable[[], object], *, repeats: int = 20, warmup: int = 3) -> float:
    """Median wall time of ``fn()`` in milliseconds."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    times.sort()
    return 1e3 * times[len(times) // 2]


def print_ratios(
    times: dict[str, float], base: str, *, label: str, width: int, ratio_width: int = 8,
    digits: int = 2,
) -> None:  # fmt: skip
    """One line per entry of ``times`` (ms): its name, its ms and its ratio to ``base``'s."""
    print(f"{label:<{width}} {'ms':>8} {'x ' + base:>{ratio_width}}")
    for name, ms in times.items():
        print(f"{name:<{width}} {ms:>8.1f} {ms / times[base]:>{ratio_width}.{digits}f}")


def interleaved_ms(
    fns: dict[str, Callable[[], object]], *, rounds: int = 3, repeats: int = 10, warmup: int = 3
) -> dict[str, float]:
    """Median-of-rounds timing of several functions, alternating between them each round.

    Alternating keeps a noisy shared machine's drift out of the ratios between them.
    """
    for fn in fns.values():
        for _ in range(warmup):
            fn()
    samples: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(rounds):
        for name, fn in fns.items():
            samples[name].append(median_ms(fn, repeats=repeats, warmup=0))
    return {name: sorted(v)[len(v) // 2] for name, v in samples.items()}

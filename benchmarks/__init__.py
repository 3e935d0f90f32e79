"""The benchmarks, one subpackage per question, run as modules from the checkout's root
(``python -m benchmarks.control.compare``); ``benchmarks/README.md`` is the index."""

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent  # the checkout: recipes/, benchmarks/, results/

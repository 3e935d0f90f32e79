"""The SAC + γ-MVE recipe and its SAC baseline, run as scripts (``python recipes/sac_gmve.py``)
or as modules from a checkout's root (``python -m recipes.sac_gmve``, ``python -m recipes.sac``).

Importable from a checkout's root (``from recipes.sac_gmve import train, update``), as the tests
and benchmarks do.
"""

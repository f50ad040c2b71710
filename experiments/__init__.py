"""Scripts that reproduce the paper's figures; run each from the repository's root, e.g.
``python -m experiments.fig4``, or all of them with ``python -m experiments``.
Their PNGs go to ``docs/figures/``."""

"""``python -m experiments``: every figure of the paper that the experiments reproduce."""

from __future__ import annotations

from . import fig2, fig3, fig4, fig7, fig8, search_and_rescue


def main() -> None:
    for module in (fig2, fig3, fig4, fig7, fig8, search_and_rescue):  # fig7, fig8: one sweep
        module.main()


if __name__ == "__main__":
    main()

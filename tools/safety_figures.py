"""The figures of docs/safety.md: a reach past a forbidden sphere (with and without the
fixture), and the margins of the two-arm example scene. The code is
``rcmarm.viz.reproduce`` (``rcmarm reproduce`` writes them too).

    python tools/safety_figures.py [OUT_DIR]        # default docs/img
"""

from __future__ import annotations

import sys

from rcmarm.viz.reproduce import rebuild_docs_img

SAFETY = ("safety_sphere", "safety_sphere_margin", "safety_two_arms")


def main() -> None:
    out = sys.argv[1] if len(sys.argv) > 1 else None
    for p in rebuild_docs_img(out, SAFETY).values():
        print(p)


if __name__ == "__main__":
    main()

"""Print the ``--env`` JSON of a generalist variant (``rgl_agent.pretrained.VARIANT_ENV``), for train.sh.

    python benchmarks/experiments/generalist/variant_env.py generalist|unicycle-generalist

A variant that is not a generalist (the specialists train in the paper's setting:
benchmarks/experiments/full_schedule) -> exit status 2 with one line naming the valid ones.
"""

from __future__ import annotations

import json
import sys

from rgl_agent.pretrained import VARIANT_ENV, VARIANTS

#: The variants trained on the mix of worlds.json (the others of VARIANTS: the specialists).
GENERALISTS = ("generalist", "unicycle-generalist")
assert set(GENERALISTS) <= set(VARIANTS), "GENERALISTS must name variants of rgl_agent.pretrained.VARIANTS"


def main(argv: list[str]) -> int:
    if len(argv) != 1 or argv[0] not in GENERALISTS:
        print(f"variant_env.py: expected one variant of {list(GENERALISTS)}, got {argv}", file=sys.stderr)
        return 2
    print(json.dumps(dict(VARIANT_ENV[argv[0]])))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

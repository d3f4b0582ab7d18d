"""Compares the installed library versions with those a policy was trained with::

    python -m valveless.training policies/ppo-vl policies/residual-ppo [--strict]

For each policy directory, prints the libraries whose installed version differs from its
manifest's ``training.versions`` (a retrain then need not reproduce it bitwise), or that they
all match. Exit status 0, or 1 with ``--strict`` when any differs or a manifest cannot be read.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from valveless import policy, training


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m valveless.training", description=__doc__.split("\n\n")[0])
    parser.add_argument("policies", nargs="+", help="policy directories (manifest.json)")
    parser.add_argument("--strict", action="store_true", help="exit status 1 when a version differs")
    args = parser.parse_args(argv)
    differs = False
    for directory in args.policies:
        try:
            record = policy.read_manifest(directory).get("training", {})
        except (OSError, ValueError) as e:
            print(f"{directory}: cannot read its manifest: {e}", file=sys.stderr)
            differs = True
            continue
        recorded = record.get("versions", {})
        name = record.get("backend", training.DEFAULT_BACKEND)
        try:
            installed = training.versions(name)
        except ImportError as e:
            print(f"{directory}: trained on the {name} backend, which is not installed ({e})")
            differs = True
            continue
        lines = training.version_differences(recorded, installed)
        if lines:
            differs = True
            print(f"{directory}: installed versions differ from its training, so a retrain need not "
                  f"reproduce it bitwise: {'; '.join(lines)}")
        else:
            print(f"{directory}: installed versions are those of its training ({len(recorded)} libraries)")
    return 1 if differs and args.strict else 0


if __name__ == "__main__":
    raise SystemExit(main())

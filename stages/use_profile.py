"""Switch profile: regenerate params.yaml from profiles/ (`python stages/use_profile.py smoke|default|paper`).

`--check NAME` exits non-zero when params.yaml differs from what NAME would generate.
"""

import argparse
import sys
from pathlib import Path

from pepperlift.config.base import ConfigError
from pepperlift.core.io import atomic_write_bytes
from pepperlift.config.profiles import render_profile

ROOT = Path(__file__).resolve().parent.parent


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("profile")
    parser.add_argument("--check", action="store_true", help="only compare params.yaml with the profile")
    parser.add_argument("--output", type=Path, default=ROOT / "params.yaml")
    args = parser.parse_args()
    try:
        text = render_profile(args.profile, ROOT / "profiles")
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    if args.check:
        current = args.output.read_text() if args.output.exists() else ""
        if current != text:
            print(f"{args.output} is not the {args.profile} profile; run `python stages/use_profile.py {args.profile}`",
                  file=sys.stderr)
            return 1
        print(f"{args.output} matches profile {args.profile}")
        return 0
    atomic_write_bytes(args.output, text.encode())
    print(f"wrote {args.output} (profile {args.profile})")
    return 0


if __name__ == "__main__":
    sys.exit(main())

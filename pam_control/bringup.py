"""Placeholder for bringup (not implemented yet)."""

import sys


def main(argv: list[str] | None = None) -> int:
    """Exit non-zero: bringup is not implemented yet."""
    print("bringup: not implemented yet", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())

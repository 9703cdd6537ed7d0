"""Placeholder for the valve_driver node (not implemented yet)."""

import sys


def main(argv: list[str] | None = None) -> int:
    """Exit non-zero: the valve_driver node is not implemented yet."""
    print("valve_driver: not implemented yet", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())

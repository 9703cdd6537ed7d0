"""Placeholder for the angle_sensor node (not implemented yet)."""

import sys


def main(argv: list[str] | None = None) -> int:
    """Exit non-zero: the angle_sensor node is not implemented yet."""
    print("angle_sensor: not implemented yet", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())

"""Placeholder for the fake_hardware node (not implemented yet)."""

import sys


def main(argv: list[str] | None = None) -> int:
    """Exit non-zero: the fake_hardware node is not implemented yet."""
    print("fake_hardware: not implemented yet", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())

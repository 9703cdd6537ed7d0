"""Placeholder for the reference_generator node (not implemented yet)."""

import sys


def main(argv: list[str] | None = None) -> int:
    """Exit non-zero: the reference_generator node is not implemented yet."""
    print("reference_generator: not implemented yet", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())

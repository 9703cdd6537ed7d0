"""Placeholder for the afsmc_controller node (not implemented yet)."""

import sys


def main(argv: list[str] | None = None) -> int:
    """Exit non-zero: the afsmc_controller node is not implemented yet."""
    print("afsmc_controller: not implemented yet", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())

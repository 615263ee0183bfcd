"""``python -m toolkit.pgk6 --generate [--geometry FILE] [--out DIR]``: write pgk6.urdf + pgk6.toml."""

from __future__ import annotations

import argparse
import logging
import sys

from ..exceptions import PinmpcError
from .geometry import default_geometry_path, generate


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m toolkit.pgk6",
                                     description="Generate the 6-PGK robot's URDF and side data from its geometry file")
    parser.add_argument("--generate", action="store_true", help="write <name>.urdf and <name>.toml")
    parser.add_argument("--geometry", default=None, help=f"geometry TOML (default: {default_geometry_path()})")
    parser.add_argument("--out", default=None, help="output folder (default: the bundled urdf/ folder)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(message)s")
    if not args.generate:
        parser.print_help()
        return 2
    try:
        urdf_path, toml_path = generate(args.geometry, args.out)
    except PinmpcError as exc:
        print(f"pgk6: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {urdf_path}")
    print(f"wrote {toml_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Make CURVE key pairs for the link:  python -m quad_hw_bridge.curve_keys DIR

Writes ``DIR/server.key`` (public) and ``DIR/server.key_secret`` for the DAQ side,
``DIR/client.key`` and ``DIR/client.key_secret`` for the learning computer, and copies the
client's public key into ``DIR/clients/`` (the DAQ side's ``curve_clients_dir``). Copy only
the files each side needs; the secret files never leave their machine.
"""
from __future__ import annotations

import argparse
import sys

from quad_hw_bridge.transport import create_keys


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="curve_keys", description=__doc__.splitlines()[0])
    p.add_argument("folder")
    args = p.parse_args(argv)
    for role, path in create_keys(args.folder).items():
        print(f"{role:14s} {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The commander from a shell, for scripts: one job or change per call, one answer line.

    python -m g2p_commander wait-ready [--timeout S]
    python -m g2p_commander babble DURATION_S [--seed N] [--timeout S]
    python -m g2p_commander refine TRIALS [--trial-duration S] [--timeout S] [--table]
    python -m g2p_commander set-plant NAME=VALUE [NAME=VALUE ...]
    python -m g2p_commander set-task NAME=VALUE [NAME=VALUE ...]
    python -m g2p_commander reset

Each prints the node's message on stdout and exits 0; a refusal prints
``[commander] ERROR: <reason>`` on stderr and exits 1, a timeout exits 3, bad arguments 2.
VALUE is YAML (``0.7``, ``[1, 1, 0.5, ...]``, ``orbit``). SIGINT or SIGTERM while a job runs
cancels it (the learner keeps what it learned) and exits 130 or 143.
"""
from __future__ import annotations

import argparse
import signal
import sys
from typing import Any

import yaml

EXIT_REFUSED, EXIT_USAGE, EXIT_TIMEOUT = 1, 2, 3


def _assignments(items: list[str], parser: argparse.ArgumentParser) -> dict[str, Any]:
    out = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or not name:
            parser.error(f"{item!r} must look like NAME=VALUE")
        try:
            out[name] = yaml.safe_load(text)
        except yaml.YAMLError:
            parser.error(f"{item!r}: the value is not valid YAML")
    return out


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m g2p_commander", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("wait-ready", help="wait until the learner's jobs are discovered")
    p.add_argument("--timeout", type=float, default=60.0, help="wall seconds (default 60)")
    p = sub.add_parser("babble", help="babble, then train")
    p.add_argument("duration_s", type=float, help="robot seconds of babbling")
    p.add_argument("--seed", type=int, default=None, help="default: the learner's seed parameter")
    p.add_argument("--timeout", type=float, default=None, help="wall seconds for the whole job")
    p = sub.add_parser("refine", help="refinement trials")
    p.add_argument("trials", type=int)
    p.add_argument("--trial-duration", type=float, default=None, help="robot seconds per trial")
    p.add_argument("--timeout", type=float, default=None, help="wall seconds for the whole job")
    p.add_argument("--table", action="store_true", help="print the trials' table after the message")
    for name in ("set-plant", "set-task"):
        p = sub.add_parser(name, help=f"{name.replace('-', ' ')} parameters")
        p.add_argument("assignments", nargs="+", metavar="NAME=VALUE")
    sub.add_parser("reset", help="call /quad/reset")
    return parser


def _on_sigterm(signum: int, frame: Any) -> None:
    raise SystemExit(128 + signum)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    values = _assignments(args.assignments, parser) if args.cmd in ("set-plant", "set-task") else {}
    signal.signal(signal.SIGTERM, _on_sigterm)
    # A background command of a script starts with SIGINT ignored; Ctrl-C at the script's
    # terminal must still cancel the job under way.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    from g2p_commander import Commander, CommanderTimeoutError, RefusedError
    from g2p_commander.errors import CommanderError

    try:
        with Commander() as cmd:
            if args.cmd == "wait-ready":
                cmd.wait_ready(args.timeout)
                print("ready")
            elif args.cmd == "babble":
                print(cmd.babble(args.duration_s, args.seed, timeout_s=args.timeout).message)
            elif args.cmd == "refine":
                result = cmd.refine(args.trials, args.trial_duration, timeout_s=args.timeout)
                print(result.message)
                if args.table:
                    print(result.table())
            elif args.cmd == "set-plant":
                cmd.set_plant(**values)
                print("set " + ", ".join(f"{k}={v}" for k, v in values.items()))
            elif args.cmd == "set-task":
                cmd.set_task(**values)
                print("set " + ", ".join(f"{k}={v}" for k, v in values.items()))
            else:
                print(cmd.reset())
    except ValueError as exc:
        print(f"[commander] ERROR: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except CommanderTimeoutError as exc:
        print(f"[commander] ERROR: {exc}", file=sys.stderr)
        return EXIT_TIMEOUT
    except (RefusedError, CommanderError) as exc:
        print(f"[commander] ERROR: {exc}", file=sys.stderr)
        return EXIT_REFUSED
    except KeyboardInterrupt:
        return 130
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())

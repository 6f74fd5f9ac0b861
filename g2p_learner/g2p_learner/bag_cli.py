"""``ros2 bag record | play | info`` where rosbag2 is not installed, with rosbag2's Jazzy arguments.

The fallback ``ros2`` command calls :func:`main` with the words after ``bag``; it also runs as
``python -m g2p_learner.bag_cli record ...``. Built on the project's recorder and replay:

    ros2 bag record [-o OUT] [-s mcap] [-a | TOPIC ... | --topics T ...] [-e REGEX] [-x REGEX]
                    [--use-sim-time] [--node-name NAME] [-p POLLING_MS] [--compression-format zstd|lz4|none]
    ros2 bag play BAG [-r RATE] [--clock [HZ]] [--topics T ...] [-l] [-d DELAY] [--start-offset S]
                  [--wait-for-subscribers [TIMEOUT_S]]
    ros2 bag info BAG [-s mcap]
    ros2 bag reindex BAG [-s mcap]

``reindex`` repairs a bag whose recorder was killed (:mod:`g2p_learner.bag_reindex`): every
MCAP file not closed properly is written again whole (summary and footer) from its readable
records, and ``metadata.yaml`` is rewritten from what the files hold, so that rosbag2,
``rosbags`` and the ``mcap`` library read every message the files held. It prints one line
per file saying what it did.

``record`` stops (and closes the bag) on Ctrl-C or SIGTERM; ``play`` returns when the bag has
played (or on Ctrl-C when looping). ``info`` prints rosbag2's summary of what the files really
hold; for a bag whose recorder was killed (metadata.yaml says less than the files hold) it
prints the files' contents and a warning on stderr. Bad input (no bag, a truncated or corrupt
bag, an output folder that exists, unknown message types) gives one ``[ERROR]`` line and exit
status 1; a wrong argument gives argparse's usage message and status 2. Never a traceback.
"""
from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from rclpy.parameter import Parameter

from g2p_learner import bag_format
from g2p_learner.bag_reader import Bag, BagError

EXIT_OK, EXIT_FAILURE, EXIT_USAGE = 0, 1, 2


def _error(msg: str) -> int:
    print(f"[ERROR] [ros2bag]: {msg}", file=sys.stderr)
    return EXIT_FAILURE


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ros2 bag", description="Various rosbag related sub-commands "
                                "(fallback of the G2P workspace: record, play, info, reindex)")
    sub = p.add_subparsers(dest="verb", metavar="Commands")

    rec = sub.add_parser("record", help="Record ROS data to a bag",
                         description="Record ROS data to a bag (MCAP storage)")
    rec.add_argument("topics_positional", nargs="*", metavar="topics", help="List of topics to record.")
    rec.add_argument("--topics", nargs="+", default=[], help="List of topics to record.")
    rec.add_argument("-a", "--all", action="store_true", help="Record all topics.")
    rec.add_argument("--all-topics", action="store_true", help="Record all topics.")
    rec.add_argument("-e", "--regex", default="", help="Record only topics matching the regular expression.")
    rec.add_argument("-x", "--exclude-regex", "--exclude", dest="exclude_regex", default="",
                     help="Exclude topics matching the regular expression.")
    rec.add_argument("-o", "--output", default="", help="Destination of the bagfile to create "
                     "(default: rosbag2_YYYY_MM_DD-HH_MM_SS).")
    rec.add_argument("-s", "--storage", default="mcap", help="Storage identifier (only mcap here).")
    rec.add_argument("-f", "--serialization-format", default="cdr", help="Serialization format (only cdr).")
    rec.add_argument("--use-sim-time", action="store_true", help="Use simulation time for message timestamps "
                     "by subscribing to the /clock topic.")
    rec.add_argument("--node-name", default="", help="Name of the recorder node (default: recorder).")
    rec.add_argument("-p", "--polling-interval", type=int, default=100,
                     help="Time in ms to wait between querying for discovering new topics.")
    rec.add_argument("--compression-format", default="zstd", choices=("zstd", "lz4", "none"),
                     help="MCAP chunk compression (rosbag2's file/message compression is not offered).")
    rec.add_argument("--max-cache-size", type=int, default=None, help="Ignored (the writer queues messages).")

    play = sub.add_parser("play", help="Play back ROS data from a bag",
                          description="Play back ROS data from a bag")
    play.add_argument("bag_path", help="Bag to open (folder with metadata.yaml, or an .mcap file).")
    play.add_argument("-s", "--storage", default="", help="Storage identifier (only mcap here).")
    play.add_argument("-r", "--rate", type=float, default=1.0, help="Rate at which to play back messages.")
    play.add_argument("--topics", nargs="+", default=[], help="Topics to replay (default: all).")
    play.add_argument("-l", "--loop", action="store_true", help="Enables loop playback.")
    play.add_argument("--clock", type=float, nargs="?", const=40.0, default=0.0, metavar="CLOCK",
                      help="Publish to /clock at a specific frequency in Hz (default 40 when given).")
    play.add_argument("-d", "--delay", type=float, default=0.0, help="Sleep duration before play (each loop), s.")
    play.add_argument("--start-offset", type=float, default=0.0, help="Start the playback this many seconds "
                      "into the bag.")
    play.add_argument("--wait-for-subscribers", type=float, nargs="?", const=10.0, default=0.0,
                      metavar="TIMEOUT_S", help="(G2P) Wait up to TIMEOUT_S for a subscriber on every topic.")

    info = sub.add_parser("info", help="Print information about a bag to the screen",
                          description="Print information about a bag to the screen")
    info.add_argument("bag_path", help="Bag to open (folder with metadata.yaml, or an .mcap file).")
    info.add_argument("-s", "--storage", default="", help="Storage identifier (only mcap here).")

    rei = sub.add_parser("reindex", help="Reconstruct metadata file for a bag",
                         description="Reconstruct metadata file for a bag (and, here, the summary and footer of "
                         "MCAP files a killed recorder left unfinished)")
    rei.add_argument("bag_path", help="Bag to open (the bag folder).")
    rei.add_argument("-s", "--storage", default="", help="Storage implementation of bag (only mcap here).")
    return p


def _check_storage(storage: str) -> int | None:
    if storage and storage != "mcap":
        return _error(f"storage {storage!r} is not available in this fallback: only mcap (use -s mcap)")
    return None


def _run(make_node, rclpy_args: list[str]) -> int:
    from g2p_common.node_main import run_node

    holder = []

    def make():
        holder.append(make_node())
        return holder[-1]

    status = run_node(make, ["ros2bag", *rclpy_args])
    if status:
        return EXIT_FAILURE
    return int(getattr(holder[0], "exit_status", 0)) if holder else EXIT_FAILURE


def record(args: argparse.Namespace) -> int:
    from g2p_learner.recorder_node import RecorderNode

    bad = _check_storage(args.storage)
    if bad is not None:
        return bad
    if args.serialization_format != "cdr":
        return _error(f"serialization format {args.serialization_format!r} is not available: only cdr")
    topics = list(args.topics_positional) + list(args.topics)
    all_topics = args.all or args.all_topics
    if not (topics or all_topics or args.regex):
        return _error("Invalid choice: Must specify topic(s), --regex, --all or --all-topics")
    if args.polling_interval <= 0:
        return _error(f"--polling-interval must be > 0 ms, got {args.polling_interval}")
    overrides = [
        Parameter("all_topics", value=bool(all_topics)),
        Parameter("regex", value=args.regex),
        Parameter("exclude_regex", value=args.exclude_regex),
        Parameter("output", value=args.output),
        Parameter("compression", value=args.compression_format),
        Parameter("discovery_period", value=args.polling_interval / 1000.0),
        Parameter("use_sim_time", value=bool(args.use_sim_time)),
    ]
    topics = [t if t.startswith("/") else "/" + t for t in topics]
    rclpy_args = ["--ros-args", "-r", f"__node:={args.node_name}"] if args.node_name else []
    return _run(lambda: RecorderNode(parameter_overrides=overrides, topics=topics), rclpy_args)


def play(args: argparse.Namespace) -> int:
    from g2p_learner.replay_node import ReplayNode

    bad = _check_storage(args.storage)
    if bad is not None:
        return bad
    overrides = [
        Parameter("bag", value=args.bag_path),
        Parameter("rate", value=float(args.rate)),
        Parameter("loop", value=bool(args.loop)),
        Parameter("clock", value=args.clock > 0),
        Parameter("delay", value=float(args.delay)),
        Parameter("start_offset", value=float(args.start_offset)),
        Parameter("wait_for_subscribers", value=args.wait_for_subscribers > 0),
    ]
    if args.clock > 0:
        overrides.append(Parameter("clock_frequency", value=float(args.clock)))
    if args.wait_for_subscribers > 0:
        overrides.append(Parameter("wait_timeout", value=float(args.wait_for_subscribers)))
    if args.topics:
        overrides.append(Parameter("topics", value=list(args.topics)))
    return _run(lambda: ReplayNode(parameter_overrides=overrides), [])


def info(args: argparse.Namespace) -> int:
    bad = _check_storage(args.storage)
    if bad is not None:
        return bad
    try:
        bag = Bag(args.bag_path)
        check = bag.check()
    except BagError as exc:
        return _error(str(exc))
    sys.stdout.write(bag_format.format_info(check.metadata, check.size_bytes))
    sys.stdout.flush()
    for w in check.warnings:
        print(f"[WARN] [ros2bag]: {w}", file=sys.stderr)
    return EXIT_OK


def reindex(args: argparse.Namespace) -> int:
    from pathlib import Path

    from g2p_learner.bag_reindex import reindex as reindex_bag

    bad = _check_storage(args.storage)
    if bad is not None:
        return bad
    path = Path(args.bag_path)
    if not path.exists():
        return _error(f"Bag path '{path}' does not exist!")
    if not path.is_dir():
        return _error(f"Must specify a bag directory (got the file {path}; give the folder that holds it)")
    try:
        report = reindex_bag(path)
    except BagError as exc:
        return _error(str(exc))
    print(report.text(), flush=True)
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``ros2 bag VERB ...``; return the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = _parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: usage error (2) or --help (0)
        return int(exc.code or 0)
    if args.verb is None:
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    return {"record": record, "play": play, "info": info, "reindex": reindex}[args.verb](args)


if __name__ == "__main__":
    raise SystemExit(main())

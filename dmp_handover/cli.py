"""The ``dmp-handover`` command and its subcommands (docs/cli.md).

Each subcommand parses its arguments here and hands the work to library code; heavy modules are
imported lazily so that ``dmp-handover --help`` is instant. Bad input (``ValueError``, missing
files) is reported on one line on stderr with exit status 2.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path

#: The controller's options (dmp_handover.control.goal_model.GOAL_MODELS, TIMINGS; written here
#: so that --help imports nothing heavy; test_goal_model checks they agree).
GOAL_MODELS = ("observed", "predicted")
TIMINGS = ("fixed", "coupled")

DEFAULT_OUT = Path("out")


def bundled_bags_dir() -> Path:
    """The directory holding the bundled recordings (``bags/`` of the source tree or share)."""
    from dmp_handover.resources import bags_dir

    return bags_dir()


def _cmd_figures(args: argparse.Namespace) -> int:
    from dmp_handover.experiment.figures import write_paper_figures

    paths = write_paper_figures(Path(args.out))
    for path in paths:
        print(path)
    return 0


def _cmd_make_bags(args: argparse.Namespace) -> int:
    from dmp_handover.recordings.synthesis import make_bags

    paths = make_bags(Path(args.out), seed=args.seed, count=args.count)
    for path in paths:
        print(path)
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    sources = [Path(b) for b in args.bags]
    if args.limit is not None:
        if args.limit < 1:
            raise ValueError(f"--limit: expected a positive number, got {args.limit}")
        sources = sources[: args.limit]
    if args.design != "demonstration":
        from dmp_handover.experiment.pairs import DESIGNS, run_pair_evaluation

        if not sources:
            raise ValueError("bags: --design needs recordings of people (KTH files or bags)")
        designs = DESIGNS if args.design == "both" else (args.design.replace("-", " "),)
        evaluation = run_pair_evaluation(
            sources, Path(args.out), designs=designs, exchange_offset=args.exchange_offset,
            processed_scale=args.processed_scale, variants=_variants(args.variants),
            settings=_settings(args),
        )
        print(evaluation.report_file)
        return 0
    from dmp_handover.experiment.evaluate import run_evaluation

    run_evaluation(
        bags=sources or None,
        demo=Path(args.demo) if args.demo else None,
        out_dir=Path(args.out),
        exchange_offset=args.exchange_offset,
        with_sweep=not args.no_sweep,
        with_figures=not args.no_figures,
        variants=_variants(args.variants),
        settings=_settings(args),
    )
    return 0


def _settings(args: argparse.Namespace):
    """The experiment's DMP settings with ``--mu`` (InputError naming a bad value)."""
    from dataclasses import replace

    from dmp_handover.experiment.settings import DEFAULT_SETTINGS

    return DEFAULT_SETTINGS if args.mu is None else replace(DEFAULT_SETTINGS, mu=args.mu)


def _variants(text: str | None) -> tuple[str, ...] | None:
    """``--variants a,b``: some of the experiment's variants (ValueError naming a bad one)."""
    from dmp_handover.experiment.variants import VARIANTS

    if not text:
        return None
    names = tuple(v.strip() for v in text.split(",") if v.strip())
    bad = [v for v in names if v not in VARIANTS]
    if bad or not names:
        raise ValueError(f"--variants: expected some of {', '.join(VARIANTS)}, got {text!r}")
    return names


def _cmd_import_kth(args: argparse.Namespace) -> int:
    from dmp_handover.recordings.kth import import_kth

    paths = import_kth(
        [Path(s) for s in args.sources], Path(args.out), processed_scale=args.processed_scale,
        pairs_dir=Path(args.pairs) if args.pairs else None, seed=args.seed,
    )
    if args.index:
        from dmp_handover.recordings.kth import write_index

        print(write_index(Path(args.out), paths, args.index))
    for path in paths:
        print(path)
    return 0


def _cmd_learn(args: argparse.Namespace) -> int:
    from dmp_handover.experiment.learn import learn_from_bag

    path = learn_from_bag(Path(args.bag), subject=args.subject, out_file=Path(args.out),
                          exchange_offset=args.exchange_offset, goal_model=args.goal_model,
                          timing=args.timing)  # fmt: skip
    print(path)
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    from dmp_handover.orchestration import run_demo

    run_demo(
        bag=Path(args.bag) if args.bag else None,
        out_dir=Path(args.out),
        start=args.start,
        mode="realtime" if args.realtime else "deterministic",
    )
    return 0


def _cmd_params(args: argparse.Namespace) -> int:
    from dmp_handover.calibration import write_parameter_files

    paths = write_parameter_files(Path(args.bag), Path(args.out))
    for path in paths:  # bag_replay last: the order in which to start the nodes
        print(f"{path.stem} --ros-args --params-file {path}")
    lines = paths[0].read_text().splitlines()
    for i, line in enumerate(lines):
        if "receiver starts moving" in line:  # the header says when, and how to start there
            print("\n".join(lines[i:i + 4]))
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    from dmp_handover.bench import run_bench

    run_bench(
        out_dir=Path(args.out), quick=args.quick, rss_minutes=args.rss_minutes,
        rate_seconds=args.rate_seconds,
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``dmp-handover``."""
    parser = argparse.ArgumentParser(
        prog="dmp-handover",
        description="Human-robot handover with Dynamic Movement Primitives (KUKA LWR 4+).",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("demo", help="run the whole ROS 2 graph over a recording and evaluate it")
    p.add_argument("--bag", help="recording to replay (default: the bundled demo sequence)")
    p.add_argument("--out", default=str(DEFAULT_OUT / "demo"), help="output directory")
    p.add_argument(
        "--start", choices=["receiver_onset", "auto"], default="receiver_onset",
        help="start the motion when the recorded receiver started (as evaluate does), or let "
        "dmp_node detect the partner's onset itself",
    )
    p.add_argument(
        "--realtime", action="store_true",
        help="replay at wall-clock speed instead of the deterministic simulated clock",
    )
    p.set_defaults(func=_cmd_demo)

    p = sub.add_parser("evaluate", help="the paper's experiment without ROS (section IV)")
    p.add_argument("bags", nargs="*", help="recordings to drive the DMP with (default: bundled)")
    p.add_argument("--demo", help="recording to learn from (default: the bundled demonstration)")
    p.add_argument("--out", default=str(DEFAULT_OUT / "evaluate"), help="output directory")
    p.add_argument(
        "--design", choices=["demonstration", "within-pair", "across-pairs", "both"],
        default="demonstration",
        help="demonstration: learn from --demo, drive the others (the paper's experiment); "
        "within-pair / across-pairs / both: recordings of several pairs of people (KTH CSV "
        "files, raw folders or bags), learn from one handover of each pair, drive the pair's "
        "others / the next pair's",
    )
    p.add_argument(
        "--exchange-offset", type=float, nargs=3, metavar=("DX", "DY", "DZ"), default=None,
        help="goal minus the observed hand, m in lwr_base (default: learned from the "
        "demonstration; 0 0 0: the paper's goal, the hand itself)",
    )
    p.add_argument("--processed-scale", type=float, default=None,
                   help="x, y scale of processed KTH files, m (default 1.25, see import-kth)")
    p.add_argument("--limit", type=int, default=None, help="only the first N recordings")
    p.add_argument("--no-sweep", action="store_true", help="skip the parameter sweeps")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--variants", default=None,
                   help="comma-separated variants to run (default: all: the paper's four, the "
                   "options predicted, coupled, predicted_coupled, and replay)")
    p.add_argument("--mu", type=float, default=None,
                   help="centre of the goal weighting w_g (eq 9-10) in normalised time, for "
                   "every DMP of the run (default 0.7, the paper's; docs/prediction_study.md "
                   "measures 0.4 on real handovers)")
    p.set_defaults(func=_cmd_evaluate)

    p = sub.add_parser(
        "import-kth", help="KTH human-human handovers (raw folders, processed CSVs) as bags",
    )
    p.add_argument("sources", nargs="+",
                   help="raw handover folders (the data set's 30 CSV files) or processed CSV "
                   "files (P<pair>_S<set>_handover_<n>.csv)")
    p.add_argument("--out", required=True, help="output directory (one bag per source)")
    p.add_argument(
        "--processed-scale", type=float, default=1.25,
        help="the chest-to-chest distance d (m) the processed files' x and y are divided by "
        "(default 1.25: the raw recordings' chest distances 1.27-1.37 m and final hand gaps "
        "0.41-0.45 m against 0.35 d in the processed files)",
    )
    p.add_argument("--pairs", default=None,
                   help="the data set's pairs/ folder (statures; default: found next to the "
                   "sources)")
    p.add_argument("--seed", type=int, default=0, help="seed of the Kinect model's noise")
    p.add_argument("--index", metavar="DEMO", default=None,
                   help="also write OUT/index.json of these bags (marked real), DEMO the "
                   "demonstration")
    p.set_defaults(func=_cmd_import_kth)

    p = sub.add_parser("figures", help="regenerate the paper's Figs 1-6 from the library")
    p.add_argument("--out", default=str(DEFAULT_OUT / "figures"), help="output directory")
    p.set_defaults(func=_cmd_figures)

    p = sub.add_parser("make-bags", help="synthesise human-human handover recordings")
    p.add_argument("--out", default=str(DEFAULT_OUT / "bags"), help="output directory")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0: the bundled set)")
    p.add_argument("--count", type=int, default=None, help="number of sequences")
    p.set_defaults(func=_cmd_make_bags)

    p = sub.add_parser("learn", help="learn a DMP from a recording and write its YAML")
    p.add_argument("bag", help="recording to learn from")
    p.add_argument("--subject", default="receiver", choices=["receiver", "giver"])
    p.add_argument("--out", default=str(DEFAULT_OUT / "dmp.yaml"), help="DMP YAML file")
    p.add_argument(
        "--exchange-offset", type=float, nargs=3, metavar=("DX", "DY", "DZ"), default=None,
        help="store this exchange offset (m, lwr_base) instead of the demonstration's",
    )
    p.add_argument("--goal-model", default=None, choices=list(GOAL_MODELS),
                   help="store the controller's goal model (default: none stored, the paper's "
                   "observed hand)")
    p.add_argument("--timing", default=None, choices=list(TIMINGS),
                   help="store the controller's timing (default: none stored, the paper's "
                   "fixed tau); the exchange lag coupled timing needs is always stored")
    p.set_defaults(func=_cmd_learn)

    p = sub.add_parser("params", help="a recording's calibration as one ROS 2 parameter file "
                       "per node, to run the graph with one process per node")
    p.add_argument("bag", help="recording to replay")
    p.add_argument("--out", default=str(DEFAULT_OUT / "params"), help="output directory")
    p.set_defaults(func=_cmd_params)

    p = sub.add_parser("bench", help="benchmarks against peers and the real-time budget")
    p.add_argument("--out", default=str(DEFAULT_OUT / "bench"), help="output directory")
    p.add_argument("--quick", action="store_true", help="short runs (CI)")
    p.add_argument("--rss-minutes", type=float, default=None,
                   help="length of the dmp_node memory run (default 10, --quick 0.5)")
    p.add_argument("--rate-seconds", type=float, default=None,
                   help="length of each rate-held run (default 60, --quick 5)")
    p.set_defaults(func=_cmd_bench)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``dmp-handover``; returns the exit status."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, FileNotFoundError, NotADirectoryError, IsADirectoryError) as exc:
        message = " ".join(str(exc).split())
        print(f"dmp-handover {args.command}: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())

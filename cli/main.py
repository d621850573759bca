"""The `mpil` command line: parses arguments and calls library functions.

No logic lives here. Library modules are imported inside the handlers so that
`mpil --help` stays fast and never imports torch.
"""

from __future__ import annotations

import argparse
import functools
import os
import signal
import sys
from collections.abc import Callable
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any, NoReturn

Handler = Callable[[argparse.Namespace], int]

# Command groups that exist in --help but are not built yet: name -> (help, plan).
_PLANNED: dict[str, tuple[str, str]] = {
    "finetune": ("Fine-tune a policy with RL (TCE, TOP-ERL, BBRL).", "RL fine-tuning with TCE/TOP-ERL/BBRL"),
}


class _Formatter(argparse.HelpFormatter):
    """Keeps subcommand help on one line (argparse under-counts the subcommand indent)."""

    def __init__(self, prog: str) -> None:
        super().__init__(prog, max_help_position=32)
        names = [*_PLANNED, "build-dataset", "dataset", "export", "train-il", "eval", "bench",
                 "demo"]
        self._action_max_length = 4 + max(map(len, names))


class Parser(argparse.ArgumentParser):
    """ArgumentParser that reports a bad argument as one line on stderr and exits 2."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _Formatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"mpil: error: {message} (see '{self.prog} --help')\n")


def _version() -> str:
    try:
        return version("mpil")
    except PackageNotFoundError:
        return "unknown"


def _positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid int value: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _int_list(text: str) -> tuple[int, ...]:
    """argparse type: comma-separated integers >= 1, e.g. '1,2'."""
    return tuple(_positive_int(part) for part in text.split(","))


def _fraction_list(text: str) -> tuple[float, ...]:
    """argparse type: comma-separated fractions in [0, 1), increasing, e.g. '0,0.25,0.5'."""
    try:
        values = tuple(float(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None
    if any(not 0 <= v < 1 for v in values) or list(values) != sorted(set(values)):
        raise argparse.ArgumentTypeError(f"expected increasing fractions in [0, 1), got {text!r}")
    return values


def _name_list(text: str) -> tuple[str, ...]:
    """argparse type: comma-separated names, e.g. 'images,labels'."""
    names = tuple(part.strip() for part in text.split(",") if part.strip())
    if not names:
        raise argparse.ArgumentTypeError("expected at least one name")
    return names


def _not_built(name: str, plan: str, args: argparse.Namespace) -> int:
    """Handler of a planned command: one line on stderr, exit status 2."""
    print(f"mpil {name}: not built yet (planned: {plan})", file=sys.stderr)
    return 2


def _demo(args: argparse.Namespace) -> int:
    from mpil.demo import prodmp_demo

    for path in prodmp_demo(Path(args.out)):
        print(path)
    return 0


def _build_mnist(args: argparse.Namespace) -> int:
    from mpil.builders.mnist import MnistConfig, build_mnist, default_workers

    cfg = MnistConfig(per_digit=args.per_digit, seed=args.seed, variation=args.variation)
    print(build_mnist(Path(args.out), cfg, workers=args.workers or default_workers(), progress=not args.quiet))
    return 0


def _build_robot(builder: str, args: argparse.Namespace) -> int:
    from mpil.builders.mnist import default_workers
    from mpil.builders.robot_demos import build_robot_demos

    print(build_robot_demos(builder, Path(args.out), num_demos=args.num_demos, seed=args.seed,
                            workers=args.workers or default_workers(), progress=not args.quiet, cameras=args.cameras))
    return 0


def _dataset_info(args: argparse.Namespace) -> int:
    import json

    from mpil.data.inspect import format_summary, summarize

    summary = summarize(Path(args.dir), verify=not args.no_verify)
    print(json.dumps(summary, indent=2) if args.json else format_summary(summary))
    return 0


def _dataset_quality(args: argparse.Namespace) -> int:
    import json

    from mpil.builders.quality import demo_quality, format_quality, plot_quality

    quality = demo_quality(Path(args.dir))
    print(json.dumps(quality, indent=2) if args.json else format_quality(quality))
    if args.plot:
        print(f"wrote {plot_quality(quality, args.plot)}")
    return 0


def _dataset_preview(args: argparse.Namespace) -> int:
    from mpil.data.inspect import preview

    print(preview(Path(args.dir), Path(args.out), count=args.count, seed=args.seed))
    return 0


def _export_lerobot(args: argparse.Namespace) -> int:
    from mpil.data.lerobot_export import export_lerobot

    print(export_lerobot(Path(args.dir), Path(args.out), repo_id=args.repo_id, max_episodes=args.max_episodes,
                         arrays=args.arrays, use_videos=not args.no_video, progress=not args.quiet))
    return 0


def _bench_data(args: argparse.Namespace) -> int:
    from mpil.bench.data import run_data_benchmark

    out = Path(args.out)
    run_data_benchmark(out, per_digit=args.per_digit, workers=args.workers, export_episodes=args.export_episodes)
    print(out)
    return 0


def _train_il(args: argparse.Namespace) -> int:
    from mpil.il.config import load_config
    from mpil.il.train import train

    cfg = load_config(Path(args.config), args.set)
    print(train(cfg, Path(args.out) if args.out else Path("runs/il") / cfg.name))
    return 0


def _eval_il(args: argparse.Namespace) -> int:
    from mpil.il.evaluate import evaluate, format_metrics

    metrics = evaluate(Path(args.run), Path(args.out) if args.out else None, split=args.split,
                       num_samples=args.samples, which=args.checkpoint,
                       replan=list(args.replan) if args.replan else None)
    print(format_metrics(metrics))
    print(Path(args.out) if args.out else Path(args.run) / "eval")
    return 0


def _bench_il(args: argparse.Namespace) -> int:
    from mpil.il.bench import speed

    speed(Path(args.data), Path(args.out), epochs=args.epochs)
    print(Path(args.out) / "speed.json")
    return 0


def _bench_envs(args: argparse.Namespace) -> int:
    from mpil.bench.envs import run_envs_benchmark

    out = Path(args.out)
    run_envs_benchmark(out, steps=args.steps, seed=args.seed, build_demos=args.build_demos)
    print(out)
    return 0


def _bench_mp(args: argparse.Namespace) -> int:
    from mpil.bench.mp import run_mp_benchmark

    out = Path(args.out)
    run_mp_benchmark(out=out, repeats=args.repeats)
    print(out)
    return 0


def _add(
    subparsers: argparse._SubParsersAction[Parser], name: str, help: str, handler: Handler
) -> Parser:
    """Add a subcommand whose parser is remembered so later errors can point at its --help."""
    sub = subparsers.add_parser(name, help=help, description=help)
    sub.set_defaults(handler=handler, _parser=sub, _accepts_extra=False)
    return sub


def _add_planned(
    subparsers: argparse._SubParsersAction[Parser],
    prefix: str,
    planned: dict[str, tuple[str, str]],
) -> None:
    """Add subcommands that only say they are not built yet; they accept any extra argument."""
    for name, (help, plan) in planned.items():
        full = f"{prefix}{name}"
        sub = _add(subparsers, name, help, functools.partial(_not_built, full, plan))
        sub.set_defaults(_accepts_extra=True)


def build_parser() -> Parser:
    """Build the `mpil` argument parser."""
    parser = Parser(prog="mpil", description="Robot skill learning with movement primitives.")
    parser.add_argument("--version", action="version", version=f"mpil {_version()}")
    groups = parser.add_subparsers(
        dest="command", metavar="<command>", required=True, parser_class=Parser
    )

    _add_data_commands(groups)
    _add_il_commands(groups)
    _add_planned(groups, "", _PLANNED)

    bench = groups.add_parser("bench", help="Run benchmarks.", description="Run benchmarks.")
    bench_cmds = bench.add_subparsers(
        dest="bench_command", metavar="<benchmark>", required=True, parser_class=Parser
    )
    mp = _add(bench_cmds, "mp", "Benchmark the movement-primitive math.", _bench_mp)
    mp.add_argument(
        "--out",
        default="runs/bench/mp.json",
        metavar="FILE",
        help="JSON result file (default: %(default)s)",
    )
    mp.add_argument(
        "--repeats",
        type=_positive_int,
        default=20,
        metavar="N",
        help="timed repeats (default: %(default)s)",
    )
    data = _add(bench_cmds, "data", "Benchmark the digit dataset build and the LeRobot export.", _bench_data)
    data.add_argument("--out", default="runs/bench/data.json", metavar="FILE",
                      help="JSON result file (default: %(default)s)")
    data.add_argument("--per-digit", type=_positive_int, default=2000, metavar="N",
                      help="samples per digit (default: %(default)s)")
    data.add_argument("--workers", type=_int_list, default=(1, 2), metavar="W,W",
                      help="worker counts to time; the first is the baseline (default: 1,2)")
    data.add_argument("--export-episodes", type=_positive_int, default=20, metavar="N",
                      help="digits exported to LeRobot for the export timing (default: %(default)s)")
    il = _add(bench_cmds, "il", "Benchmark IL training: ProDMP vs NN-DMP, both MSE.", _bench_il)
    il.add_argument("--data", default="datasets/mnist/data", metavar="DIR",
                    help="digit dataset (default: %(default)s)")
    il.add_argument("--out", default="runs/bench/il", metavar="DIR", help="output folder (default: %(default)s)")
    il.add_argument("--epochs", type=_positive_int, default=2, metavar="N",
                    help="epochs timed per pipeline (default: %(default)s)")
    envs = _add(bench_cmds, "envs", "Benchmark the box-pushing env and the demo builds.", _bench_envs)
    envs.add_argument("--out", default="runs/bench/envs.json", metavar="FILE",
                      help="JSON result file (default: %(default)s)")
    envs.add_argument("--steps", type=_positive_int, default=20_000, metavar="N",
                      help="control steps per timing (default: %(default)s)")
    envs.add_argument("--seed", type=int, default=0, metavar="S", help="seed (default: %(default)s)")
    envs.add_argument("--build-demos", type=int, default=10, metavar="N",
                      help="demos of each set to build for the build timing, 0 to skip (default: %(default)s)")

    demo = _add(groups, "demo", "Plot a ProDMP demo to PNG files.", _demo)
    demo.add_argument(
        "--out", default="runs/demo", metavar="DIR", help="output folder (default: %(default)s)"
    )
    return parser


def _add_il_commands(groups: argparse._SubParsersAction[Parser]) -> None:
    """train-il and eval il."""
    train = _add(groups, "train-il", "Train an imitation-learning model from a config.", _train_il)
    train.add_argument("--config", required=True, metavar="YAML", help="e.g. configs/il/one_digit.yaml")
    train.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="override a config field, e.g. train.epochs=5 (repeatable)")
    train.add_argument("--out", default=None, metavar="RUN_DIR",
                       help="run folder; resumes from its checkpoint (default: runs/il/<config name>)")

    evaluate = groups.add_parser("eval", help="Evaluate a run (metrics, figures).",
                                 description="Evaluate a run (metrics, figures).")
    kinds = evaluate.add_subparsers(dest="eval_kind", metavar="<kind>", required=True, parser_class=Parser)
    il = _add(kinds, "il", "Test metrics and figures of an imitation-learning run.", _eval_il)
    il.add_argument("run", metavar="RUN_DIR", help="a train-il run folder")
    il.add_argument("--out", default=None, metavar="DIR", help="output folder (default: RUN_DIR/eval)")
    il.add_argument("--split", default="test", help="dataset split (default: %(default)s)")
    il.add_argument("--samples", type=_positive_int, default=20, metavar="N",
                    help="trajectory samples per input (default: %(default)s)")
    il.add_argument("--checkpoint", choices=("best", "last"), default="best", help="which checkpoint (default: best)")
    il.add_argument("--replan", type=_fraction_list, default=None, metavar="F,F",
                    help="also execute with replanning at these fractions of the motion, e.g. 0,0.25,0.5")


def _add_data_commands(groups: argparse._SubParsersAction[Parser]) -> None:
    """build-dataset, dataset info/preview and export lerobot."""
    build = groups.add_parser("build-dataset", help="Build a dataset (mnist, box-push, pick).",
                              description="Build a dataset (mnist, box-push, pick).")
    builders = build.add_subparsers(dest="builder", metavar="<dataset>", required=True, parser_class=Parser)
    mnist = _add(builders, "mnist", "Build synthetic-MNIST digits with their pen trajectories.", _build_mnist)
    mnist.add_argument("--out", default="datasets/mnist/data", metavar="DIR",
                       help="dataset folder (default: %(default)s)")
    mnist.add_argument("--per-digit", type=_positive_int, default=2000, metavar="N",
                       help="samples per digit (default: %(default)s)")
    mnist.add_argument("--seed", type=int, default=0, metavar="S", help="dataset seed (default: %(default)s)")
    mnist.add_argument("--workers", type=_positive_int, default=None, metavar="W",
                       help="worker processes (default: the usable cores); the result does not depend on it")
    mnist.add_argument("--variation", type=float, default=1.0, metavar="V",
                       help="scale of the shape variability of the strokes (default: %(default)s)")
    mnist.add_argument("--quiet", action="store_true", help="no progress bar")
    for name, builder, what, demos in (("box-push", "box_push", "box-pushing", 225),
                                       ("pick", "pick", "pick-with-shift", 100)):
        sub = _add(builders, name, f"Build {what} teleop demos (scripted operator, mink IK).",
                   functools.partial(_build_robot, builder))
        sub.add_argument("--out", default=f"datasets/{builder}/data", metavar="DIR",
                         help="dataset folder (default: %(default)s)")
        sub.add_argument("--num-demos", type=_positive_int, default=demos, metavar="N",
                         help="successful demos to keep (default: %(default)s)")
        sub.add_argument("--seed", type=int, default=0, metavar="S", help="dataset seed (default: %(default)s)")
        sub.add_argument("--workers", type=_positive_int, default=None, metavar="W",
                         help="worker processes (default: the usable cores); the result does not depend on it")
        sub.add_argument("--cameras", action="store_true", help="also store frames of the front camera")
        sub.add_argument("--quiet", action="store_true", help="no progress bar")

    dataset = groups.add_parser("dataset", help="Inspect a built dataset (info, quality, preview).",
                                description="Inspect a built dataset (info, quality, preview).")
    cmds = dataset.add_subparsers(dest="dataset_command", metavar="<command>", required=True, parser_class=Parser)
    info = _add(cmds, "info", "Print a summary of a dataset.", _dataset_info)
    info.add_argument("dir", metavar="DIR", help="dataset folder (or its dataset.h5)")
    info.add_argument("--json", action="store_true", help="print the summary as JSON")
    info.add_argument("--no-verify", action="store_true", help="skip the checksum verification")
    quality = _add(cmds, "quality", "Demo quality of a box-push or pick set: final errors, shifts, smoothness.",
                   _dataset_quality)
    quality.add_argument("dir", metavar="DIR", help="dataset folder (or its dataset.h5)")
    quality.add_argument("--json", action="store_true", help="print the report as JSON (with the per-demo values)")
    quality.add_argument("--plot", metavar="FILE", help="also write histograms of the per-demo values (PNG)")
    prev = _add(cmds, "preview", "Draw a grid of dataset items to a PNG file.", _dataset_preview)
    prev.add_argument("dir", metavar="DIR", help="dataset folder (or its dataset.h5)")
    prev.add_argument("--out", required=True, metavar="PNG", help="output image")
    prev.add_argument("--count", type=_positive_int, default=30, metavar="N", help="items (default: %(default)s)")
    prev.add_argument("--seed", type=int, default=0, metavar="S", help="which items (default: %(default)s)")

    export = groups.add_parser("export", help="Export a dataset (lerobot).", description="Export a dataset (lerobot).")
    formats = export.add_subparsers(dest="format", metavar="<format>", required=True, parser_class=Parser)
    lerobot = _add(formats, "lerobot", "Write a dataset in the LeRobot v3.0 format.", _export_lerobot)
    lerobot.add_argument("dir", metavar="DIR", help="dataset folder (or its dataset.h5)")
    lerobot.add_argument("--out", required=True, metavar="OUT", help="new LeRobot dataset folder (must not exist)")
    lerobot.add_argument("--repo-id", default=None, metavar="ID", help="dataset name (default: local/<builder>)")
    lerobot.add_argument("--max-episodes", type=_positive_int, default=None, metavar="N",
                         help="export only the first N items (default: all)")
    lerobot.add_argument("--arrays", type=_name_list, default=None, metavar="A,B",
                         help="store arrays to export (default: all); fewer features export faster")
    lerobot.add_argument("--no-video", action="store_true", help="per-step cameras as images, not video")
    lerobot.add_argument("--quiet", action="store_true", help="no progress bar")


def main(argv: list[str] | None = None) -> int:
    """Run the `mpil` command line and return its exit status."""
    parser = build_parser()
    try:
        args, extra = parser.parse_known_args(argv)
        if extra and not args._accepts_extra:
            args._parser.error(f"unrecognized arguments: {' '.join(extra)}")
    except SystemExit as exc:  # --help, --version and argument errors
        return exc.code if isinstance(exc.code, int) else 2
    try:
        handler: Handler = args.handler
        status = handler(args)
        sys.stdout.flush()  # so that a closed pipe shows here, not at exit
        return status
    except BrokenPipeError:  # the reader left (`mpil dataset info DS | head -3`): stop quietly, as `cat` does
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # or Python's exit flush fails again
        return 128 + signal.SIGPIPE  # what a shell reports for a program a closed pipe stopped
    except KeyboardInterrupt:
        print("mpil: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        if not isinstance(exc, ValueError | OSError):  # user errors; anything else is a bug: traceback
            raise
        print(f"mpil: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())

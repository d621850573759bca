"""The `mpil` command line: parses arguments and calls library functions.

No logic lives here. Library modules are imported inside the handlers so that
`mpil --help` stays fast and never imports torch.
"""

from __future__ import annotations

import argparse
import functools
import sys
from collections.abc import Callable
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any, NoReturn

Handler = Callable[[argparse.Namespace], int]

# Command groups that exist in --help but are not built yet: name -> (help, plan).
_PLANNED: dict[str, tuple[str, str]] = {
    "build-dataset": ("Build a dataset (mnist, box-push, pick).", "digit and robot-demo dataset builders"),
    "dataset": ("Inspect a built dataset (info, preview).", "dataset info and preview"),
    "train-il": ("Train an imitation-learning model from a config.", "deep ProDMP imitation-learning trainer"),
    "finetune": ("Fine-tune a policy with RL (TCE, TOP-ERL, BBRL).", "RL fine-tuning with TCE/TOP-ERL/BBRL"),
    "export": ("Export a dataset (lerobot).", "LeRobot v3.0 dataset export"),
    "eval": ("Evaluate an IL or RL run (metrics, figures).", "evaluation of IL and RL runs"),
}
_PLANNED_BENCH: dict[str, tuple[str, str]] = {
    "data": ("Benchmark dataset loading.", "dataset loading benchmark"),
    "envs": ("Benchmark simulation environments.", "environment step benchmark"),
    "il": ("Benchmark imitation-learning training.", "imitation-learning training benchmark"),
}


class _Formatter(argparse.HelpFormatter):
    """Keeps subcommand help on one line (argparse under-counts the subcommand indent)."""

    def __init__(self, prog: str) -> None:
        super().__init__(prog, max_help_position=32)
        names = [*_PLANNED, *_PLANNED_BENCH, "bench", "demo"]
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


def _not_built(name: str, plan: str, args: argparse.Namespace) -> int:
    """Handler of a planned command: one line on stderr, exit status 2."""
    print(f"mpil {name}: not built yet (planned: {plan})", file=sys.stderr)
    return 2


def _demo(args: argparse.Namespace) -> int:
    from mpil.demo import prodmp_demo

    for path in prodmp_demo(Path(args.out)):
        print(path)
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
    _add_planned(bench_cmds, "bench ", _PLANNED_BENCH)

    demo = _add(groups, "demo", "Plot a ProDMP demo to PNG files.", _demo)
    demo.add_argument(
        "--out", default="runs/demo", metavar="DIR", help="output folder (default: %(default)s)"
    )
    return parser


def _user_error_types() -> tuple[type[BaseException], ...]:
    """Errors shown as one line: ValueError, OSError and (once imported) mpil.errors.MpilError."""
    base = getattr(sys.modules.get("mpil.errors"), "MpilError", None)
    extra = (base,) if isinstance(base, type) and issubclass(base, BaseException) else ()
    return (ValueError, OSError, *extra)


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
        return handler(args)
    except KeyboardInterrupt:
        print("mpil: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        if not isinstance(exc, _user_error_types()):
            raise
        print(f"mpil: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())

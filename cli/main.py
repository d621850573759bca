"""The `mpil` command line: parses arguments and calls library functions.

No logic lives here. Every command is one row of `COMMANDS`: its words, its help, the handler that calls the
library, and its options (shared ones from `_OPTIONS`). Library modules are imported inside the handlers so
that `mpil --help` stays fast and never imports torch.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import signal
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

from mpil.io import package_version

Handler = Callable[[argparse.Namespace], int]


class _Formatter(argparse.HelpFormatter):
    """Keeps subcommand help on one line (argparse under-counts the subcommand indent)."""

    def __init__(self, prog: str) -> None:
        super().__init__(prog, max_help_position=32)
        self._action_max_length = 4 + len("build-dataset")  # the longest command word


class Parser(argparse.ArgumentParser):
    """ArgumentParser that reports a bad argument as one line on stderr and exits 2."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _Formatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"mpil: error: {message} (see '{self.prog} --help')\n")


# -- argument types -------------------------------------------------------------------------------------------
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


def _pair_list(text: str) -> tuple[tuple[str, str], ...]:
    """argparse type: comma-separated KEY=VALUE pairs, e.g. 'operator/command=action'."""
    pairs = tuple(tuple(part.split("=", 1)) for part in _name_list(text))
    if any(len(p) != 2 or not p[0] or not p[1] for p in pairs):
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE pairs separated by commas, got {text!r}")
    return pairs  # type: ignore[return-value]


# -- handlers: call the library, print where the output went ----------------------------------------------------
def _workers(args: argparse.Namespace) -> int:
    from mpil.builders.mnist import default_workers

    return args.workers or default_workers()


def _demo(args: argparse.Namespace) -> int:
    from mpil.demo import run_demo

    run_demo(Path(args.out), seed=args.seed, progress=not args.quiet)
    return 0


def _build_mnist(args: argparse.Namespace) -> int:
    from mpil.builders.mnist import MnistConfig, build_mnist

    cfg = MnistConfig(per_digit=args.per_digit, seed=args.seed, variation=args.variation)
    print(build_mnist(Path(args.out), cfg, workers=_workers(args), progress=not args.quiet))
    return 0


def _build_robot(builder: str, args: argparse.Namespace) -> int:
    from mpil.builders.robot_demos import build_robot_demos, format_coverage
    from mpil.data import open_dataset

    target = getattr(args, "target", None)
    path = build_robot_demos(builder, Path(args.out), num_demos=args.num_demos, seed=args.seed,
                             workers=_workers(args), progress=not args.quiet, cameras=args.cameras,
                             max_attempts=args.max_attempts, demo_kwargs={"target": target} if target else None)
    if not args.quiet:
        with open_dataset(path) as ds:
            if "coverage" in ds.info.extra:
                print(format_coverage(ds.info.extra["coverage"]), file=sys.stderr)
    print(path)
    return 0


def _build_metaworld(args: argparse.Namespace) -> int:
    from mpil.builders.metaworld_demos import build_metaworld_demos, describe_attempts
    from mpil.data import open_dataset

    path = build_metaworld_demos(args.task, Path(args.out or f"datasets/metaworld/data/{args.task}"),
                                 num_demos=args.num_demos, seed=args.seed, workers=_workers(args),
                                 progress=not args.quiet)
    with open_dataset(path) as ds:
        print(describe_attempts(ds.info.extra), file=sys.stderr)
    print(path)
    return 0


def _dataset_info(args: argparse.Namespace) -> int:
    from mpil.data.inspect import format_summary, summarize

    summary = summarize(Path(args.dir), verify=not args.no_verify)
    print(json.dumps(summary, indent=2) if args.json else format_summary(summary))
    return 0


def _dataset_quality(args: argparse.Namespace) -> int:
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
                         arrays=args.arrays, use_videos=not args.no_video, progress=not args.quiet,
                         rename=dict(args.rename or ()), workers=args.workers))
    return 0


def _import_lerobot(args: argparse.Namespace) -> int:
    from mpil.data.lerobot_import import import_lerobot

    print(import_lerobot(Path(args.dir), Path(args.out), state=args.state, action=args.action,
                         splits=dict(args.splits) if args.splits else None, force=args.force, progress=not args.quiet))
    return 0


def _import_robomimic(args: argparse.Namespace) -> int:
    from mpil.data.robomimic_import import import_robomimic

    print(import_robomimic(Path(args.file), Path(args.out), state=args.state, fps=args.fps, splits=args.splits,
                           force=args.force, progress=not args.quiet))
    return 0


def _train_il(args: argparse.Namespace) -> int:
    from mpil.il.config import load_il_config
    from mpil.il.train import train

    cfg = load_il_config(Path(args.config), args.set)
    print(train(cfg, Path(args.out) if args.out else Path("runs/il") / cfg.name))
    return 0


def _eval_il(args: argparse.Namespace) -> int:
    from mpil.il.evaluate import evaluate_runs, format_any

    results = evaluate_runs(list(args.run), Path(args.out) if args.out else None, rollouts=args.rollouts,
                            workers=args.workers, which=args.checkpoint, progress=not args.quiet,
                            split=args.split, num_samples=args.samples,
                            replan=list(args.replan) if args.replan else None, data=args.data)
    for metrics in results:
        print(format_any(metrics))
    return 0


def _config_show(args: argparse.Namespace) -> int:
    import yaml

    from mpil.resolve import resolve_config

    kind, tree = resolve_config(Path(args.config), args.set)
    print(f"# {kind.upper()} config {args.config}, resolved (bases merged, defaults filled in, overrides applied)")
    print(yaml.safe_dump(tree, sort_keys=False), end="")
    return 0


def _bench_mp(args: argparse.Namespace) -> int:
    from mpil.bench.mp import run_mp_benchmark

    run_mp_benchmark(out=Path(args.out), repeats=args.repeats, rounds=args.rounds, threads=args.threads,
                     mp_pytorch=False if args.no_mp_pytorch else None, compiled=args.compile)
    print(args.out)
    return 0


def _bench_data(args: argparse.Namespace) -> int:
    from mpil.bench.data import run_data_benchmark

    run_data_benchmark(Path(args.out), per_digit=args.per_digit, workers=args.workers,
                       rounds=args.rounds, threads=args.threads)
    print(args.out)
    return 0


def _bench_export(args: argparse.Namespace) -> int:
    from mpil.bench.export import run_export_benchmark

    run_export_benchmark(Path(args.out), box_push=Path(args.box_push), digits=Path(args.digits),
                         episodes=args.episodes, workers=args.workers, full=args.full, full_digits=args.full_digits,
                         rounds=args.rounds, threads=args.threads)
    print(args.out)
    return 0


def _bench_import(args: argparse.Namespace) -> int:
    from mpil.bench.imports import run_import_benchmark

    run_import_benchmark(Path(args.out), box_push=Path(args.box_push), lerobot=Path(args.lerobot) if args.lerobot
                         else None, rounds=args.rounds, threads=args.threads)
    print(args.out)
    return 0


def _bench_il(args: argparse.Namespace) -> int:
    from mpil.bench.il import speed

    speed(Path(args.data), Path(args.out), epochs=args.epochs, rounds=args.rounds, threads=args.threads,
          target_px=args.target_px, target_overrides=args.set)
    print(Path(args.out) / "speed.json")
    return 0


def _bench_il_robot(args: argparse.Namespace) -> int:
    from mpil.bench.il_robot import robot_speed

    robot_speed(Path(args.config), Path(args.out), data=args.data, epochs=args.epochs, rollouts=args.rollouts,
                workers=tuple(args.workers))
    print(Path(args.out) / "speed.json")
    return 0


def _eval_lerobot(args: argparse.Namespace) -> int:
    from mpil.il.closed_loop import format_closed_loop
    from mpil.il.lerobot_policy import evaluate_lerobot

    metrics = evaluate_lerobot(Path(args.policy), Path(args.data), Path(args.out) if args.out else None,
                               rollouts=args.rollouts, workers=args.workers or 1, seed=args.seed,
                               progress=not args.quiet)
    print(format_closed_loop(metrics))
    return 0


def _bench_envs(args: argparse.Namespace) -> int:
    from mpil.bench.envs import run_envs_benchmark

    run_envs_benchmark(Path(args.out), steps=args.steps, seed=args.seed, build_demos=args.build_demos,
                       rounds=args.rounds, threads=args.threads)
    print(args.out)
    return 0


def _bench_metaworld(args: argparse.Namespace) -> int:
    from mpil.bench.metaworld import REFERENCE, run_metaworld_benchmark

    run_metaworld_benchmark(Path(args.out), tasks=list(args.tasks) if args.tasks else None, episodes=args.episodes,
                            seed=args.seed, workers=_workers(args),
                            reference=None if args.no_reference else Path(args.reference or REFERENCE),
                            progress=not args.quiet)
    print(args.out)
    return 0


def _bench_metaworld_env(args: argparse.Namespace) -> int:
    from mpil.bench.metaworld import run_metaworld_env_benchmark

    run_metaworld_env_benchmark(Path(args.out), task=args.task, episodes=args.episodes, seed=args.seed)
    print(args.out)
    return 0


def _finetune(args: argparse.Namespace) -> int:
    from mpil.rl import trainer
    from mpil.rl.config import load_rl_config

    cfg = load_rl_config(Path(args.config), args.set)
    out = Path(args.out) if args.out else Path("runs/rl") / cfg.name
    print(trainer(args.algo or cfg.algo)(cfg, out, init=Path(args.init) if args.init else None))
    return 0


def _eval_rl(args: argparse.Namespace) -> int:
    from mpil.rl.evaluate import evaluate_runs, format_summary

    summary = evaluate_runs([Path(r) for r in args.runs], Path(args.out) if args.out else None,
                            episodes=args.episodes, checkpoint=args.checkpoint)
    print(format_summary(summary))
    return 0


def _eval_rl_compare(args: argparse.Namespace) -> int:
    from mpil.rl.evaluate import compare_curves

    def labelled(items: list[str], what: str) -> dict[str, Path]:
        pairs = [item.partition("=") for item in items]
        if any(not sep or not label for label, sep, _ in pairs):
            raise ValueError(f"rl-compare expects LABEL=SUMMARY_JSON {what}")
        return {label: Path(path) for label, _, path in pairs}

    print(compare_curves(labelled(args.summaries, "arguments"), Path(args.out),
                         labelled(args.reference, "after --reference")))
    return 0


def _bench_rl(args: argparse.Namespace) -> int:
    from mpil.bench.rl import run_rl_benchmark

    run_rl_benchmark(Path(args.out), episodes=args.episodes, repeats=args.repeats)
    print(args.out)
    return 0


def _bench_replay(args: argparse.Namespace) -> int:
    from mpil.bench.replay import format_results, run_replay_benchmark

    print(format_results(run_replay_benchmark(Path(args.data), Path(args.out), demos=args.demos)))
    return 0


def _sweep_args(args: argparse.Namespace) -> dict[str, Any]:
    return {"out": Path(args.out) if args.out else None, "smoke": args.smoke, "overrides": args.set}


def _sweep_run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from mpil.sweep.runner import format_result, run_sweep

    result = run_sweep(Path(args.spec), executor=args.executor, jobs=args.jobs, progress=not args.quiet,
                       on_event=lambda line: tqdm.write(line, file=sys.stderr), **_sweep_args(args))
    print(format_result(result))
    return 0 if result.ok else 1


def _sweep_status(args: argparse.Namespace) -> int:
    from mpil.sweep.runner import format_status, sweep_status

    print(format_status(*sweep_status(Path(args.spec), **_sweep_args(args))))
    return 0


def _sweep_report(args: argparse.Namespace) -> int:
    from mpil.sweep.report import report_sweep

    path = report_sweep(Path(args.spec), partial=args.partial, **_sweep_args(args))
    print(f"{path}\n{path.with_suffix('.md')}")
    return 0


def _sweep_show(args: argparse.Namespace) -> int:
    from mpil.sweep.executors import check_executor
    from mpil.sweep.plan import build_plan
    from mpil.sweep.runner import format_plan

    plan = build_plan(Path(args.spec), **_sweep_args(args))
    if args.executor == "slurm":
        check_executor("submitit-local")  # the sbatch file needs submitit, not a cluster
    print(format_plan(plan, executor=args.executor, jobs=args.jobs))
    return 0


# -- the command table ------------------------------------------------------------------------------------------
Option = tuple[tuple[str, ...], dict[str, Any]]


def _opt(*flags: str, **kwargs: Any) -> Option:
    return flags, kwargs


def _out(default: str | None, what: str = "output folder", metavar: str = "DIR", **kwargs: Any) -> Option:
    text = f"{what} (default: %(default)s)" if default is not None else what
    return _opt("--out", default=default, metavar=metavar, help=text, **kwargs)


_OPTIONS: dict[str, Option] = {
    "seed": _opt("--seed", type=int, default=0, metavar="S", help="seed (default: %(default)s)"),
    "workers": _opt("--workers", type=_positive_int, default=None, metavar="W",
                    help="worker processes (default: the usable cores); the result does not depend on it"),
    "quiet": _opt("--quiet", action="store_true", help="no progress bar"),
    "json": _opt("--json", action="store_true", help="print the result as JSON"),
    "dir": _opt("dir", metavar="DIR", help="dataset folder (or its dataset.h5)"),
}
_BUILD = ("seed", "workers", "quiet")


def _robot_build(name: str, builder: str, what: str, demos: int, extra: tuple = ()) -> tuple:
    return (("build-dataset", name), f"Build {what} teleop demos (scripted operator, mink IK).",
            functools.partial(_build_robot, builder),
            [_out(f"datasets/{builder}/data", "dataset folder"),
             _opt("--num-demos", type=_positive_int, default=demos, metavar="N",
                  help="successful demos to keep (default: %(default)s)"),
             _opt("--max-attempts", type=_positive_int, default=None, metavar="N",
                  help="attempts before the build gives up (default: 4 x --num-demos)"),
             _opt("--cameras", action="store_true", help="also store frames of the front camera"), *extra, *_BUILD])


def _sweep_options(executor: bool = False) -> list:
    """The options every `mpil sweep` command shares (the sweep is the spec at one size in one folder)."""
    options: list = [
        _opt("spec", metavar="SPEC", help="experiment spec, e.g. configs/experiments/smoke.yaml"),
        _out(None, "sweep folder (default: runs/sweeps/<spec name>, with _smoke for --smoke)"),
        _opt("--smoke", action="store_true", help="the spec's smoke size (every cell shrunk, for tests)"),
        _opt("--set", action="append", default=[], metavar="KEY=VALUE",
             help="override a config field of every cell, e.g. train.threads=1 (repeatable)")]
    if executor:
        options += [_opt("--executor", choices=("local", "submitit-local", "slurm"), default="local",
                         help="local process pool, submitit's local executor, or SLURM job arrays through submitit "
                              "(pip install 'mpil[cluster]') (default: %(default)s)"),
                    _opt("--jobs", type=_positive_int, default=1, metavar="N",
                         help="cells at a time (SLURM: array parallelism) (default: %(default)s)")]
    return options


GROUPS: dict[str, str] = {
    "build-dataset": "Build a dataset (mnist, box-push, pick, metaworld).",
    "dataset": "Inspect a built dataset (info, quality, preview).",
    "export": "Export a dataset (lerobot).",
    "import": "Import a dataset in another format into mpil's episode store (lerobot, robomimic).",
    "eval": "Evaluate a run (metrics, figures).",
    "config": "Inspect experiment configs (show).",
    "bench": "Run benchmarks.",
    "sweep": "Run experiment sweeps (configs x seeds x overrides) and regenerate their results.",
}

# (words, help, handler, options): an option is a name of _OPTIONS or an (flags, kwargs) pair
COMMANDS: list[tuple] = [
    (("build-dataset", "mnist"), "Build synthetic-MNIST digits with their pen trajectories.", _build_mnist,
     [_out("datasets/mnist/data", "dataset folder"),
      _opt("--per-digit", type=_positive_int, default=2000, metavar="N",
           help="samples per digit (default: %(default)s)"),
      _opt("--variation", type=float, default=1.0, metavar="V",
           help="scale of the shape variability of the strokes (default: %(default)s)"), *_BUILD]),
    _robot_build("box-push", "box_push", "box-pushing", 225, (
        _opt("--target", choices=("fixed", "random"), default="fixed",
             help="fixed: the imitation task (fixed target, 3 s); random: the RL benchmark's (random box and "
                  "target, 2 s, mpil/BoxPushingDense-v0) (default: %(default)s)"),)),
    _robot_build("pick", "pick", "pick-with-shift", 100),
    (("build-dataset", "metaworld"), "Build demos of a Meta-World task by its scripted expert (kept where it "
                                     "succeeds at the last step).", _build_metaworld,
     [_opt("--task", required=True, metavar="NAME", help="MT50 task, e.g. reach-v3"),
      _out(None, "dataset folder (default: datasets/metaworld/data/<task>)"),
      _opt("--num-demos", type=_positive_int, default=50, metavar="N",
           help="successful demos to keep (default: %(default)s)"), *_BUILD]),
    (("dataset", "info"), "Print a summary of a dataset.", _dataset_info,
     ["dir", "json", _opt("--no-verify", action="store_true", help="skip the checksum verification")]),
    (("dataset", "quality"), "Demo quality of a box-push or pick set: final errors, shifts, smoothness.",
     _dataset_quality,
     ["dir", "json", _opt("--plot", metavar="FILE", help="also write histograms of the per-demo values (PNG)")]),
    (("dataset", "preview"), "Draw a grid of dataset items to a PNG file.", _dataset_preview,
     ["dir", _out(None, "output image", metavar="PNG", required=True),
      _opt("--count", type=_positive_int, default=30, metavar="N", help="items (default: %(default)s)"),
      _opt("--seed", type=int, default=0, metavar="S", help="which items (default: %(default)s)")]),
    (("export", "lerobot"), "Write a dataset in the LeRobot v3.0 format.", _export_lerobot,
     ["dir", _out(None, "new LeRobot dataset folder (must not exist)", metavar="OUT", required=True),
      _opt("--repo-id", default=None, metavar="ID", help="dataset name (default: local/<builder>)"),
      _opt("--max-episodes", type=_positive_int, default=None, metavar="N",
           help="export only the first N items (default: all)"),
      _opt("--arrays", type=_name_list, default=None, metavar="A,B",
           help="store arrays to export (default: all); fewer features export faster"),
      _opt("--rename", type=_pair_list, default=None, metavar="ARRAY=FEATURE,...",
           help="LeRobot feature of a per-step array, e.g. operator/command=action"),
      _opt("--no-video", action="store_true", help="per-step cameras as images, not video"),
      _opt("--workers", type=_positive_int, default=1, metavar="W",
           help="processes, each exporting a range of the episodes, merged by lerobot's aggregate_datasets "
                "(default: %(default)s; the frames do not depend on it)"), "quiet"]),
    (("import", "lerobot"), "Import a LeRobot v3.0 dataset folder as an mpil episode dataset.", _import_lerobot,
     [_opt("dir", metavar="DIR", help="LeRobot dataset folder (holding meta/info.json)"),
      _out(None, "new dataset folder", required=True),
      _opt("--state", default="observation.state", metavar="FEATURE",
           help="feature with the role state (default: %(default)s)"),
      _opt("--action", default="action", metavar="FEATURE", help="feature with the role action (default: %(default)s)"),
      _opt("--splits", type=_pair_list, default=None, metavar="NAME=A:B,...",
           help="episode ranges of the splits, e.g. train=0:40,valid=40:50 (default: meta/info.json's splits)"),
      _opt("--force", action="store_true", help="replace a dataset already in --out"), "quiet"]),
    (("import", "robomimic"), "Import a robomimic HDF5 file as an mpil episode dataset.", _import_robomimic,
     [_opt("file", metavar="FILE", help="robomimic HDF5 file (data/demo_N/obs/..., actions, rewards, dones)"),
      _out(None, "new dataset folder", required=True),
      _opt("--state", default=None, metavar="KEY", help="array with the role state, e.g. obs/robot0_eef_pos "
           "(default: states, where the file has it)"),
      _opt("--fps", type=float, default=None, metavar="HZ",
           help="control rate (default: env_args' env_kwargs.control_freq)"),
      _opt("--splits", type=_name_list, default=None, metavar="A,B",
           help="filter keys (mask/<key>) that become the splits; they must not share demos "
                "(default: those of train, valid, test the file has)"),
      _opt("--force", action="store_true", help="replace a dataset already in --out"), "quiet"]),
    (("train-il",), "Train an imitation-learning model from a config.", _train_il,
     [_opt("--config", required=True, metavar="YAML", help="e.g. configs/il/one_digit.yaml"),
      _opt("--set", action="append", default=[], metavar="KEY=VALUE",
           help="override a config field, e.g. train.epochs=5 (repeatable)"),
      _out(None, "run folder; resumes from its checkpoint (default: runs/il/<config name>)", metavar="RUN_DIR")]),
    (("eval", "il"), "Test metrics and figures of imitation-learning policies (robot ones: closed loop in MuJoCo).",
     _eval_il,
     [_opt("run", metavar="RUN_DIR|POLICY_FILE", nargs="+", help="train-il run folders or policy files "
           "(RUN/policy.pt, also copied alone; several robot ones: also a comparison figure)"),
      _out(None, "output folder (default: RUN_DIR/eval or POLICY_eval beside the file; several: OUT/<folder or file "
           "name>, with its parent folders where names repeat)"),
      _opt("--rollouts", type=_positive_int, default=None, metavar="N",
           help="robot runs: closed-loop starts (default: the config's closed_loop.rollouts)"),
      "workers", "quiet",
      # None when not given, so that an option of the other run kind is refused only when asked for
      _opt("--split", default=None, help="dataset split: digit runs' samples; robot runs' starts, before "
           "fresh ones (default: test)"),
      _opt("--samples", type=_positive_int, default=None, metavar="N",
           help="digit runs: trajectory samples per input (default: 20)"),
      _opt("--checkpoint", choices=("best", "last"), default=None,
           help="run folders: which checkpoint (default: best)"),
      _opt("--data", default=None, metavar="DIR", help="the dataset, where it is not at the path the run or policy "
           "file records (checked to be the one it was trained on)"),
      _opt("--replan", type=_fraction_list, default=None, metavar="F,F",
           help="digit runs: also execute with replanning at these fractions of the motion, e.g. 0,0.25,0.5")]),
    (("eval", "lerobot"), "Closed-loop box-push metrics of a lerobot Diffusion Policy checkpoint.", _eval_lerobot,
     [_opt("policy", metavar="PRETRAINED_DIR", help="lerobot-train output .../checkpoints/<step>/pretrained_model"),
      _opt("--data", default="datasets/box_push/data", metavar="DIR",
           help="box-push demo set whose test split (then fresh seeds) gives the starts (default: %(default)s)"),
      _out(None, "output folder (default: PRETRAINED_DIR/../eval)"),
      _opt("--rollouts", type=_positive_int, default=100, metavar="N", help="starts (default: %(default)s)"),
      "workers", "seed", "quiet"]),
    (("finetune",), "Train or fine-tune an episodic ProDMP policy with RL (TCE, BBRL, TOP-ERL).", _finetune,
     [_opt("--algo", choices=("tce", "bbrl", "top_erl"), default=None,
           help="the algorithm (default: the config's algo; a different one is refused)"),
      _opt("--config", required=True, metavar="YAML", help="e.g. configs/rl/box_push_fixed_target_tce_cpu.yaml"),
      _opt("--set", action="append", default=[], metavar="KEY=VALUE",
           help="override a config field, e.g. train.iterations=50 (repeatable)"),
      _out(None, "run folder; resumes from its checkpoint (default: runs/rl/<config name>)", metavar="RUN_DIR"),
      _opt("--init", default=None, metavar="RUN", help="start the policy mean from this train-il run's model")]),
    (("eval", "rl-compare"), "Plot the IQM learning curves of several 'eval rl' summaries together.",
     _eval_rl_compare,
     [_opt("summaries", nargs="+", metavar="LABEL=JSON", help="e.g. TCE=runs/rl/bp_tce/eval/summary.json"),
      _out(None, "output image", metavar="PNG", required=True),
      _opt("--reference", action="append", default=[], metavar="LABEL=JSON",
           help="a summary drawn as a dashed line at its last value, e.g. 'IL only=runs/rl/il_only/eval/summary.json' "
                "(repeatable)")]),
    (("eval", "rl"), "Learning curves, final IQM with CIs over seeds, smoothness of RL runs.", _eval_rl,
     [_opt("runs", nargs="+", metavar="RUN_DIR", help="finetune run folders (one per seed) of one configuration"),
      _out(None, "output folder (default: RUN_DIR/eval of the first run)"),
      _opt("--episodes", type=_positive_int, default=20, metavar="N",
           help="mean-policy episodes per run for smoothness and the final rates (default: %(default)s)"),
      _opt("--checkpoint", choices=("last", "best"), default=None,
           help="evaluate this checkpoint instead of the one each run keeps (its train.keep)")]),
    (("config", "show"), "Print a config fully resolved, as a run would record it.", _config_show,
     [_opt("config", metavar="YAML", help="an IL or RL config, e.g. configs/il/box_push.yaml"),
      _opt("--set", action="append", default=[], metavar="KEY=VALUE",
           help="override a config field, e.g. train.epochs=5 (repeatable)")]),
    (("bench", "mp"), "Benchmark the movement-primitive math.", _bench_mp,
     [_out("runs/bench/mp.json", "JSON result file", metavar="FILE"),
      _opt("--repeats", type=_positive_int, default=10, metavar="N",
           help="timed repeats per case and round (default: %(default)s)"),
      _opt("--rounds", type=_positive_int, default=3, metavar="N",
           help="interleaved rounds over all cases (default: %(default)s)"),
      _opt("--threads", type=_positive_int, default=1, metavar="N",
           help="torch threads, recorded with the load average (default: %(default)s)"),
      _opt("--no-mp-pytorch", action="store_true",
           help="skip mp_pytorch 0.1.4 even where the bench extra is installed"),
      _opt("--compile", action="store_true",
           help="also time ProDMP.compile() on the precomputed basis (compiles each pass and batch once, "
                "~3-60 s each; the first calls are recorded apart)")]),
    (("bench", "data"), "Benchmark the digit dataset build.", _bench_data,
     [_out("runs/bench/data.json", "JSON result file", metavar="FILE"),
      _opt("--per-digit", type=_positive_int, default=2000, metavar="N",
           help="samples per digit (default: %(default)s)"),
      _opt("--workers", type=_int_list, default=(1, 2), metavar="W,W",
           help="worker counts to time; the first is the baseline (default: 1,2)"),
      _opt("--rounds", type=_positive_int, default=1, metavar="N",
           help="rounds over the worker counts, medians reported (default: %(default)s)"),
      _opt("--threads", type=_positive_int, default=1, metavar="N",
           help="torch threads, recorded with the load average (default: %(default)s)")]),
    (("bench", "export"), "Benchmark the LeRobot export against lerobot's own per-frame writer.", _bench_export,
     [_out("runs/bench/export.json", "JSON result file", metavar="FILE"),
      _opt("--box-push", default="datasets/box_push/data", metavar="DIR",
           help="box-push demo set (default: %(default)s)"),
      _opt("--digits", default="datasets/mnist/data", metavar="DIR", help="digit dataset (default: %(default)s)"),
      _opt("--episodes", type=_positive_int, default=20, metavar="N",
           help="items of each set for the baseline comparison (default: %(default)s)"),
      _opt("--workers", type=_int_list, default=(1, 2), metavar="W,W",
           help="worker counts of the fast writer (default: 1,2)"),
      _opt("--full", action="store_true", help="also export the whole sets with the fast writer (minutes)"),
      _opt("--full-digits", type=_positive_int, default=None, metavar="N",
           help="with --full: only the first N digits (default: all)"),
      _opt("--rounds", type=_positive_int, default=1, metavar="N",
           help="rounds over the cases, medians reported (default: %(default)s)"),
      _opt("--threads", type=_positive_int, default=1, metavar="N",
           help="torch threads, recorded with the load average (default: %(default)s)")]),
    (("bench", "import"), "Benchmark the LeRobot import of the box-push demos' export (and check it is exact).",
     _bench_import,
     [_out("runs/bench/import.json", "JSON result file", metavar="FILE"),
      _opt("--box-push", default="datasets/box_push/data", metavar="DIR",
           help="box-push demo set, exported first (untimed) (default: %(default)s)"),
      _opt("--lerobot", default=None, metavar="DIR", help="an existing LeRobot export of --box-push to import instead"),
      _opt("--rounds", type=_positive_int, default=3, metavar="N", help="timed imports, medians reported "
           "(default: %(default)s)"),
      _opt("--threads", type=_positive_int, default=1, metavar="N",
           help="torch threads, recorded with the load average (default: %(default)s)")]),
    (("bench", "il"), "Benchmark IL training: time to 1 px; ProDMP vs NN-DMP, both MSE.", _bench_il,
     [_opt("--data", default="datasets/mnist/data", metavar="DIR", help="digit dataset (default: %(default)s)"),
      _out("runs/bench/il"),
      _opt("--epochs", type=_positive_int, default=2, metavar="N",
           help="epochs timed per pipeline and round (default: %(default)s)"),
      _opt("--rounds", type=_positive_int, default=3, metavar="N",
           help="interleaved rounds of the epoch timing (default: %(default)s)"),
      _opt("--threads", type=_positive_int, default=1, metavar="N", help="torch threads (default: %(default)s)"),
      _opt("--target-px", type=float, default=1.0, metavar="PX",
           help="train configs/il/one_digit.yaml and report when its validation RMSE first reaches PX "
                "(0: skip; minutes of CPU) (default: %(default)s)"),
      _opt("--set", action="append", default=[], metavar="KEY=VALUE",
           help="override of the time-to-target config (repeatable)")]),
    (("bench", "rl"), "Benchmark episodic rollouts (1 and 2 workers vs raw env.step), one TCE update against its "
                      "iteration's rollout, and TOP-ERL iterations of the paper config and the CPU preset "
                      "(rollout, critic, policy; the critic before issue 32 and now).",
     _bench_rl,
     [_out("runs/bench/rl.json", "JSON result file", metavar="FILE"),
      _opt("--episodes", type=_positive_int, default=8, metavar="N",
           help="box-pushing episodes per rollout timing (default: %(default)s)"),
      _opt("--repeats", type=_positive_int, default=3, metavar="N",
           help="interleaved repeats, medians reported (default: %(default)s)")]),
    (("bench", "il-robot"), "Benchmark robot IL: one training epoch and closed-loop rollouts per second.",
     _bench_il_robot,
     [_opt("--config", default="configs/il/box_push.yaml", metavar="YAML", help="robot config (default: %(default)s)"),
      _opt("--data", default=None, metavar="DIR", help="demo set (default: the config's data.path)"),
      _out("runs/bench/il_robot"),
      _opt("--epochs", type=_positive_int, default=1, metavar="N", help="epochs timed (default: %(default)s)"),
      _opt("--rollouts", type=_positive_int, default=10, metavar="N",
           help="closed-loop rollouts timed per worker count (default: %(default)s)"),
      _opt("--workers", type=_int_list, default=(1, 2), metavar="W,W", help="worker counts (default: 1,2)")]),
    (("bench", "replay"), "Replay box-push demos open loop as fitted joint ProDMPs through the stiff and the "
     "soft PD (the IL -> RL controller choice).", _bench_replay,
     [_opt("--data", default="datasets/box_push/data", metavar="DIR", help="box-push dataset (default: %(default)s)"),
      _out("runs/bench/replay.json", "JSON result file", metavar="FILE"),
      _opt("--demos", type=_positive_int, default=30, metavar="N",
           help="the first N demos of the set (default: %(default)s)")]),
    (("bench", "envs"), "Benchmark the box-pushing env and the demo builds.", _bench_envs,
     [_out("runs/bench/envs.json", "JSON result file", metavar="FILE"),
      _opt("--steps", type=_positive_int, default=20_000, metavar="N",
           help="control steps per timing (default: %(default)s)"), "seed",
      _opt("--build-demos", type=int, default=10, metavar="N",
           help="demos of each set to build for the build timing, 0 to skip (default: %(default)s)"),
      _opt("--rounds", type=_positive_int, default=3, metavar="N",
           help="interleaved rounds of the three timings, medians reported (default: %(default)s)"),
      _opt("--threads", type=_positive_int, default=1, metavar="N",
           help="torch threads, recorded with the load average (default: %(default)s)")]),
    (("bench", "metaworld"), "Check metaworld's scripted experts on the MT50 tasks against the stored reference "
                             "run (success at the last and at any step, steps to success).", _bench_metaworld,
     [_out("runs/bench/metaworld.json", "JSON result file", metavar="FILE"),
      _opt("--tasks", type=_name_list, default=None, metavar="T,T", help="tasks, e.g. reach-v3,push-v3 "
           "(default: all 50)"),
      _opt("--episodes", type=_positive_int, default=3, metavar="N",
           help="episodes per task, in metaworld's MT1 contexts (at most 50) (default: %(default)s)"),
      _opt("--seed", type=int, default=42, metavar="S", help="seed of the MT1 contexts (default: %(default)s)"),
      _opt("--reference", default=None, metavar="FILE",
           help="reference run to compare with (default: the one stored in mpil/bench/reference)"),
      _opt("--no-reference", action="store_true", help="no comparison (e.g. to write a new reference file)"),
      "workers", "quiet"]),
    (("bench", "metaworld-env"), "Benchmark the episodic Meta-World env (ProDMP + P-controller) against the raw "
                                 "metaworld env with the same actions, in steps per CPU second.", _bench_metaworld_env,
     [_out("runs/bench/metaworld_env.json", "JSON result file", metavar="FILE"),
      _opt("--task", default="pick-place-v3", metavar="NAME", help="MT50 task (default: %(default)s)"),
      _opt("--episodes", type=_positive_int, default=10, metavar="N",
           help="episodes of 500 steps per timing (default: %(default)s)"), "seed"]),
    (("sweep", "run"), "Run or continue the cells of an experiment spec; writes the report when all are done.",
     _sweep_run, _sweep_options(executor=True) + ["quiet"]),
    (("sweep", "status"), "Cells done / running / failed / pending of a sweep, with their folders.", _sweep_status,
     _sweep_options()),
    (("sweep", "report"), "Write results.json, results.md and the figures of a finished sweep.", _sweep_report,
     _sweep_options() + [_opt("--partial", action="store_true", help="leave out the cells not done yet")]),
    (("sweep", "show"), "Print every cell's commands (a dry run); with --executor slurm the sbatch file.", _sweep_show,
     _sweep_options(executor=True)),
    (("demo",), "Run the whole pipeline on small defaults: digits -> IL, demos -> LeRobot (a few minutes).", _demo,
     [_out("runs/demo"), "seed", "quiet"]),
]


def build_parser() -> Parser:
    """The `mpil` argument parser, built from `COMMANDS`."""
    parser = Parser(prog="mpil", description="Robot skill learning with movement primitives.")
    parser.add_argument("--version", action="version", version=f"mpil {package_version()}")
    top = parser.add_subparsers(dest="command", metavar="<command>", required=True, parser_class=Parser)
    groups: dict[str, argparse._SubParsersAction] = {}
    for words, help, handler, options in COMMANDS:
        where = top
        if len(words) == 2:
            if words[0] not in groups:
                group = top.add_parser(words[0], help=GROUPS[words[0]], description=GROUPS[words[0]])
                groups[words[0]] = group.add_subparsers(dest=f"{words[0]}_command", metavar="<command>",
                                                        required=True, parser_class=Parser)
            where = groups[words[0]]
        sub = where.add_parser(words[-1], help=help, description=help)
        # a planned command (options None) accepts anything and only says it is not built
        sub.set_defaults(handler=handler, _parser=sub, _accepts_extra=options is None)
        for option in options or ():
            flags, kwargs = _OPTIONS[option] if isinstance(option, str) else option
            sub.add_argument(*flags, **kwargs)
    return parser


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

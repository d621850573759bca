"""The documentation runs as written and stays current.

* **Examples run.** For each page of `DOCS`, its ```python blocks, and for the guides of `RUN_COMMANDS` also
  their ```bash blocks, run in document order in one fresh interpreter, in an empty working directory that
  has `configs/` linked in. `mpil ...` lines run in-process (`cli.main.main`) with the small sizes of `TINY`
  appended (argparse keeps the last value of an option, and a later `--set` wins), so a guide shows the real
  command and the test runs it in seconds; python blocks get `PY_TINY`'s substitutions. ```shell blocks are
  shown, not run (loops over seeds, hour-long trainings): they are only parsed (next point).
* **Commands are current.** Every `mpil` command in a bash or shell block of the docs (not the dated notes),
  README.md and configs/README.md parses with the current command line, and the config it names resolves with
  its `--set` overrides.
* **Links resolve.** Every relative link and image in docs/, README.md and configs/README.md names an existing
  file, and an `#anchor` a heading of the target page.
* **Reference pages match the code.** docs/reference/cli.md has a section per command whose options exist
  (`python tests/test_docs.py` regenerates those sections from `mpil --help`); docs/reference/configs.md has a
  row per config key with its current default.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import re
import shlex
import subprocess
import sys
import typing
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

# page -> whether its ```bash blocks run (python blocks always run)
DOCS = {
    "README.md": False,
    "docs/guides/prodmp.md": False,
    "docs/guides/envs.md": False,
    "docs/reference/rl.md": False,
    "docs/guides/imitation.md": True,
    "docs/guides/datasets.md": True,
    "docs/guides/finetuning.md": True,
    "docs/guides/lerobot.md": True,
    "docs/guides/metaworld.md": True,
}
RUN_COMMANDS = [doc for doc, bash in DOCS.items() if bash]

# command words -> arguments appended to every such command of a guide: the smallest sizes that still work
FINETUNE = ["--set", "train.iterations=1", "--set", "env.episodes=2", "--set", "env.eval_episodes=2",
            "--set", "env.eval_every=1", "--set", "env.workers=1", "--set", "train.threads=1",
            "--set", "train.progress=false"]
TINY: dict[tuple[str, ...], list[str]] = {
    ("build-dataset", "mnist"): ["--per-digit", "6", "--workers", "1", "--quiet"],  # 60 digits: 40 / 10 / 10
    ("build-dataset", "box-push"): ["--num-demos", "8", "--workers", "1", "--quiet"],  # the smallest with a test split
    ("build-dataset", "pick"): ["--num-demos", "8", "--workers", "1", "--quiet"],
    ("build-dataset", "metaworld"): ["--num-demos", "8", "--workers", "1", "--quiet"],
    ("bench", "metaworld"): ["--tasks", "reach-v3", "--episodes", "1", "--workers", "1", "--quiet"],
    ("bench", "metaworld-env"): ["--episodes", "1"],
    ("dataset", "info"): [],
    ("dataset", "quality"): [],
    ("dataset", "preview"): ["--count", "6"],
    ("export", "lerobot"): ["--quiet"],
    ("import", "lerobot"): ["--quiet"],
    ("import", "robomimic"): ["--quiet"],
    ("train-il",): ["--set", "train.epochs=1", "--set", "train.threads=1", "--set", "train.progress=false"],
    ("eval", "il"): [],  # by run kind, in the driver: robot runs 2 rollouts on 1 worker, digit runs 2 samples
    ("eval", "rl"): ["--episodes", "2"],
    ("finetune",): FINETUNE,
    ("config", "show"): [],
}
TOP_ERL = ["--set", "top_erl.batch_size=2", "--set", "top_erl.buffer_size=4", "--set", "top_erl.critic_start=1",
           "--set", "top_erl.policy_start=1"]
PY_TINY = [(r"train\.epochs=\d+", "train.epochs=1"), (r"train\.iterations=\d+", "train.iterations=1")]

# runs the steps of one page in order; argv[1] is the JSON list of steps
DRIVER = r"""
import json, subprocess, sys
from pathlib import Path
import yaml
from cli.main import main

def eval_il_tiny(argv):
    runs = [a for a in argv[2:] if not a.startswith("-") and (Path(a) / "config.yaml").exists()]
    robot = any(yaml.safe_load((Path(r) / "config.yaml").read_text())["data"]["observation_keys"] for r in runs)
    return ["--rollouts", "2", "--workers", "1", "--quiet"] if robot else ["--samples", "2", "--quiet"]

scope = {"__name__": "__main__"}
for step in json.loads(sys.argv[1]):
    where = step["where"]
    print(f"--- {where}", flush=True)
    if step["kind"] == "mpil":
        argv = step["argv"] + (eval_il_tiny(step["argv"]) if step["argv"][:2] == ["eval", "il"] else [])
        print("mpil " + " ".join(argv), flush=True)
        status = main(argv)
        if status != 0:
            sys.exit(f"{where}: 'mpil {' '.join(argv)}' exited with {status}")
    elif step["kind"] == "sh":
        subprocess.run(step["line"], shell=True, check=True)
    else:
        exec(compile(step["code"], where, "exec"), scope)
"""


# -- reading the pages ----------------------------------------------------------------------------------------
def blocks(text: str) -> list[tuple[str, str, int]]:
    """(language, body, line number) of every fenced block, indented ones included."""
    found, lines, i = [], text.splitlines(), 0
    while i < len(lines):
        m = re.match(r"\s*```(\w*)\s*$", lines[i])
        if m:
            indent = len(lines[i]) - len(lines[i].lstrip())
            j = i + 1
            while j < len(lines) and not lines[j].strip().startswith("```"):
                j += 1
            found.append((m.group(1), "\n".join(ln[indent:] for ln in lines[i + 1:j]), i + 1))
            i = j
        i += 1
    return found


def command_lines(body: str) -> list[str]:
    """The command lines of a shell block: continuations joined, comments and heredoc bodies dropped."""
    out, pending, heredoc = [], "", None
    for line in body.splitlines():
        if heredoc is not None:
            if line.strip() == heredoc:
                heredoc = None
            continue
        m = re.search(r"<<-?\s*'?(\w+)'?", line)
        if m:
            heredoc = m.group(1)
        if line.rstrip().endswith("\\"):
            pending += line.rstrip()[:-1] + " "
            continue
        line = pending + line
        pending = ""
        if line.strip() and not line.strip().startswith("#"):
            out.append(line.strip())
    return out


def mpil_commands(line: str) -> list[list[str]]:
    """The argument lists of every `mpil` command in a shell line (loops, && and env prefixes included); a word
    that is a whole shell variable (`$seed`) becomes "1" ("tce" after --algo), other words keep their `$`."""
    try:
        lexer = shlex.shlex(line, posix=True, punctuation_chars=";&|()")
        lexer.whitespace_split, lexer.commenters = True, "#"
        raw = list(lexer)
        tokens = [re.sub(r"^\$\{?\w+\}?$", "tce" if before == "--algo" else "1", tok)
                  for before, tok in zip(["", *raw], raw)]
    except ValueError:  # unbalanced quotes of a python -c one-liner
        return []
    commands, current, start, prev = [], None, True, ""
    for tok in tokens:
        if tok and set(tok) <= set(";&|()"):
            if current is not None:
                commands.append(current)
            current, start = None, True
        elif current is not None:
            current.append(tok)
        elif start and tok == "mpil":
            current = []
        else:  # what may stand before a command: keywords, VAR=value, taskset -c N
            start = tok in ("do", "then", "else", "time", "env", "taskset", "-c") or prev == "-c" \
                or ("=" in tok and not tok.startswith("-"))
        prev = tok
    if current is not None:
        commands.append(current)
    return commands


def steps_of(doc: str, run_bash: bool) -> list[dict]:
    text = (ROOT / doc).read_text()
    steps = []
    for lang, body, line in blocks(text):
        where = f"{doc}:{line}"
        if lang == "python":
            for pattern, small in PY_TINY:
                body = re.sub(pattern, small, body)
            steps.append({"kind": "py", "code": body, "where": where})
        elif lang == "bash" and run_bash:
            for cmd in command_lines(body):
                words = shlex.split(cmd, comments=True)
                if any(w in ("for", "while", "if", "do", "done", "&&", "||", "|") or ";" in w or "$(" in w
                       for w in words):
                    raise AssertionError(f"{where}: '{cmd}' is not a plain command; put loops in a ```shell block")
                while words and re.match(r"[A-Z_]+=", words[0]):  # env prefixes: the driver sets what matters
                    words = words[1:]
                if words[0] != "mpil":
                    steps.append({"kind": "sh", "line": cmd, "where": where})
                    continue
                argv = words[1:]
                key = next((k for k in TINY if tuple(argv[:len(k)]) == k), None)
                assert key is not None, f"{where}: no tiny settings for 'mpil {' '.join(argv[:2])}' (add it to TINY)"
                extra = TINY[key] + (TOP_ERL if key == ("finetune",) and "top_erl" in argv else [])
                steps.append({"kind": "mpil", "argv": argv + extra, "where": where})
    return steps


# -- the examples run ------------------------------------------------------------------------------------------
# the LeRobot guide trains through lerobot-train (~40 s): opt in with -m slow, as the default run must stay short
SLOW_DOCS = ("docs/guides/lerobot.md",)


@pytest.mark.parametrize("doc", [pytest.param(d, marks=pytest.mark.slow) if d in SLOW_DOCS else d for d in DOCS])
def test_examples_run(doc: str, tmp_path: Path) -> None:
    steps = steps_of(doc, DOCS[doc])
    assert steps, f"{doc} has nothing to run"
    (tmp_path / "configs").symlink_to(ROOT / "configs")
    env = {**os.environ, "MPLBACKEND": "Agg", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
           "HF_HUB_OFFLINE": "1", "HF_HOME": str(tmp_path / "hf"), "PYTHONPATH": str(ROOT),
           # the venv's scripts (lerobot-train, lerobot-eval) found as in an activated venv
           "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    result = subprocess.run([sys.executable, "-c", DRIVER, json.dumps(steps)], cwd=tmp_path, capture_output=True,
                            text=True, timeout=900, env=env)
    assert result.returncode == 0, f"{doc}:\n{result.stdout[-2000:]}\n{result.stderr[-4000:]}"


# -- commands and links are current ----------------------------------------------------------------------------
def checked_pages() -> list[Path]:
    pages = [p for p in sorted((ROOT / "docs").rglob("*.md")) if "notes" not in p.relative_to(ROOT / "docs").parts]
    return [ROOT / "README.md", ROOT / "configs" / "README.md", *pages]


def all_pages() -> list[Path]:
    return [ROOT / "README.md", ROOT / "configs" / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]


def test_commands_parse_and_configs_resolve() -> None:
    from cli.main import build_parser
    from mpil.resolve import resolve_config

    parser, problems, seen = build_parser(), [], 0
    for page in checked_pages():
        for lang, body, line in blocks(page.read_text()):
            if lang not in ("bash", "shell"):
                continue
            for cmd in command_lines(body):
                for argv in mpil_commands(cmd):
                    seen += 1
                    where = f"{page.relative_to(ROOT)}:{line}: mpil {' '.join(argv)}"
                    try:
                        args = parser.parse_args(argv)
                    except SystemExit:
                        problems.append(f"{where}: does not parse")
                        continue
                    config = getattr(args, "config", None)
                    if (argv[0] in ("train-il", "finetune") or argv[:2] == ["config", "show"]) and config \
                            and "$" not in config:
                        sets = [s for s in args.set if "$" not in s]
                        try:
                            resolve_config(ROOT / config, sets)
                        except (ValueError, OSError) as exc:
                            problems.append(f"{where}: {exc}")
    assert seen > 50, f"only {seen} mpil commands found in the docs"
    assert not problems, "\n".join(problems)


def slug(heading: str) -> str:
    """GitHub's anchor of a heading."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading.strip().lower())
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def anchors(page: Path) -> set[str]:
    found, counts, fence = set(), {}, False
    for line in page.read_text().splitlines():
        if line.lstrip().startswith("```"):
            fence = not fence
        m = re.match(r"#{1,6} (.*)", line)
        if m and not fence:
            base = slug(m.group(1))
            n = counts.get(base, 0)
            found.add(base if n == 0 else f"{base}-{n}")
            counts[base] = n + 1
    return found


def test_relative_links_resolve() -> None:
    broken = []
    for page in all_pages():
        text = re.sub(r"`[^`\n]*`", "", re.sub(r"```.*?```", "", page.read_text(), flags=re.S))
        for target in re.findall(r"\]\(([^)\s]+)\)", text):
            if re.match(r"[a-z]+:", target):
                continue
            path, _, anchor = target.partition("#")
            dest = (page.parent / path).resolve() if path else page
            where = f"{page.relative_to(ROOT)}: ({target})"
            if not dest.exists():
                broken.append(f"{where}: no such file")
            elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
                broken.append(f"{where}: no heading with that anchor")
    assert not broken, "\n".join(broken)


# -- reference pages match the code ----------------------------------------------------------------------------
CLI_PAGE = ROOT / "docs" / "reference" / "cli.md"
CLI_MARK = "<!-- The sections below are `mpil <command> --help`"


def cli_help() -> list[tuple[str, str]]:
    """(command words, --help text at 110 columns) of every command, in the order of `cli.main.COMMANDS`."""
    from cli.main import COMMANDS, build_parser

    columns = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "110"  # argparse's width
    try:
        parser, out = build_parser(), []
        for words, *_ in COMMANDS:
            sub = parser
            for word in words:
                action = next(a for a in sub._actions if isinstance(a, argparse._SubParsersAction))
                sub = action.choices[word]
            out.append((" ".join(words), sub.format_help()))
    finally:
        if columns is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = columns
    return out


def write_cli_page() -> None:
    """Regenerate the command table and the --help sections of docs/reference/cli.md (the text above the table and
    the table's "used in" column are kept)."""
    text = CLI_PAGE.read_text()
    intro = text.split("| command | what it does | used in |")[0].rstrip()
    used = dict(re.findall(r"^\| \[`mpil ([^`]+)`\]\(#[^)]*\) \| .*? \| (.*) \|$", text, re.M))
    lines = [intro, "", "| command | what it does | used in |", "|---|---|---|"]
    helps = cli_help()
    for words, help_text in helps:
        summary = help_text.split("\n\n")[1].strip().replace("\n", " ")
        lines.append(f"| [`mpil {words}`](#mpil-{words.replace(' ', '-')}) | {summary} | {used.get(words, '')} |")
    lines += ["", CLI_MARK + " at 110 columns; tests/test_docs.py checks that every",
              "     command has one and that every option it names exists. -->", ""]
    for words, help_text in helps:
        lines += [f"## `mpil {words}`", "", "```text", help_text.rstrip(), "```", ""]
    CLI_PAGE.write_text("\n".join(lines).rstrip() + "\n")


def test_cli_reference_is_current() -> None:
    text = CLI_PAGE.read_text()
    sections = dict(re.findall(r"^## `mpil ([^`]+)`\n\n```text\n(.*?)```", text, re.M | re.S))
    hint = "; regenerate the sections with `python tests/test_docs.py`"
    for words, help_text in cli_help():
        assert words in sections, f"docs/reference/cli.md has no section for 'mpil {words}'{hint}"
        options = set(re.findall(r"(?<![\w-])--[a-z][\w-]*", help_text))
        documented = set(re.findall(r"(?<![\w-])--[a-z][\w-]*", sections[words]))
        assert documented <= options, f"'mpil {words}' has no option {sorted(documented - options)}{hint}"
        assert options <= documented, f"docs/reference/cli.md lacks 'mpil {words}' {sorted(options - documented)}{hint}"
    known = {words for words, _ in cli_help()}
    assert set(sections) <= known, f"docs/reference/cli.md documents no-longer-existing {sorted(set(sections) - known)}"


def config_rows(cls: type, prefix: str = "", defaults: object | None = None) -> list[tuple[str, str]]:
    """(dotted key, default as the page writes it) of every field of a config schema; a section's defaults are
    its field's default (the RL `mp` is not the class defaults of `MPSpec`)."""
    rows, hints = [], typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        value = f.default_factory() if f.default is dataclasses.MISSING else f.default
        if defaults is not None:
            value = getattr(defaults, f.name)
        if dataclasses.is_dataclass(hints[f.name]):
            rows += config_rows(hints[f.name], f"{prefix}{f.name}.", value)
            continue
        shown = f'"{value}"' if isinstance(value, str) else str(value).lower() if isinstance(value, bool) \
            else repr(value).replace("'", '"')
        rows.append((f"{prefix}{f.name}", shown))
    return rows


def test_config_reference_is_current() -> None:
    from mpil.il.config import ILConfig
    from mpil.rl.config import RLConfig

    text = (ROOT / "docs" / "reference" / "configs.md").read_text()
    il, rl = text.split("## RL schema")
    for cls, part in ((ILConfig, il), (RLConfig, rl)):
        documented = dict(re.findall(r"^\| `([\w.]+)` \| .*? \| `(.*?)` \|", part, re.M))
        for key, default in config_rows(cls):
            assert key in documented, f"docs/reference/configs.md ({cls.__name__}) lacks a row for `{key}` " \
                                      f"(default `{default}`)"
            assert documented[key] == default, \
                f"docs/reference/configs.md: `{key}` defaults to `{default}`, the page says `{documented[key]}`"
        extra = set(documented) - {key for key, _ in config_rows(cls)}
        assert not extra, f"docs/reference/configs.md ({cls.__name__}) documents unknown keys {sorted(extra)}"


if __name__ == "__main__":
    write_cli_page()
    print(f"wrote {CLI_PAGE.relative_to(ROOT)}")

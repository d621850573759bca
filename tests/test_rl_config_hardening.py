"""RL configs and the RL loop refuse what would crash later or train nothing, in one line (issue 27, part 2)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from cli.main import main
from conftest import default_sigint
from mpil.rl import top_erl
from mpil.rl.config import check_top_erl_schedule, load_rl_config
from mpil.rl.tce import train as train_tce
from mpil.runs import DivergedError, load_checkpoint

ROOT = Path(__file__).resolve().parents[1]
BANDIT = ROOT / "configs/rl/bandit.yaml"
BANDIT_TOP_ERL = ROOT / "configs/rl/bandit_top_erl.yaml"
BOX_TCE = ROOT / "configs/rl/box_push_fixed_target_tce_cpu.yaml"
# the box-pushing preset cut to seconds: 4 episodes, a 2-episode evaluation, few epochs
TINY_BOX = ["env.episodes=4", "env.eval_episodes=2", "train.epochs=2", "critic.epochs=2", "train.progress=false"]


def finetune(capsys: pytest.CaptureFixture[str], algo: str, config: Path, out: Path, *sets: str) -> tuple[int, str]:
    """`mpil finetune` in this process: (exit status, stderr)."""
    args = ["finetune", "--algo", algo, "--config", str(config), "--out", str(out)]
    for item in sets:
        args += ["--set", item]
    status = main(args)
    return status, capsys.readouterr().err


# -- the config names its algorithm -----------------------------------------------------------------------------------
def test_finetune_trains_the_configs_algo_and_refuses_another_in_one_line(tmp_path, capsys, monkeypatch) -> None:
    status, err = finetune(capsys, "bbrl", BANDIT, tmp_path / "run")
    assert status == 1 and err == ("mpil: error: --algo bbrl differs from the config's algo (tce); leave --algo out "
                                   "or set algo: bbrl\n") and not (tmp_path / "run").exists()
    monkeypatch.chdir(tmp_path)  # without --out: runs/rl/<config name>
    assert main(["finetune", "--config", str(BANDIT), "--set", "train.iterations=1", "--set", "train.epochs=1",
                 "--set", "critic.epochs=1", "--set", "train.progress=false"]) == 0
    assert load_checkpoint(tmp_path / "runs/rl/bandit/checkpoints/last.pt")["algo"] == "tce"


# -- item 4: TOP-ERL settings under which it never trains -----------------------------------------------------------
def test_top_erl_buffer_smaller_than_its_batch_is_refused() -> None:
    with pytest.raises(ValueError, match=r"top_erl\.buffer_size \(16\).*top_erl\.batch_size \(32\)"):
        load_rl_config(BANDIT_TOP_ERL, ["top_erl.buffer_size=16"])


def test_top_erl_policy_start_after_the_last_iteration_is_refused(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    with pytest.raises(ValueError, match=r"top_erl\.policy_start \(5\).*train\.iterations \(4\)"):
        top_erl.train(load_rl_config(BANDIT_TOP_ERL, ["train.iterations=4"]), out)
    assert not out.exists() and not list(tmp_path.iterdir())  # refused before a run folder or its lock
    # the CPU preset cut to a smoke test, through the CLI: one line
    status, err = finetune(capsys, "top_erl", ROOT / "configs/rl/box_push_fixed_target_top_erl_cpu.yaml", out,
                           "train.iterations=6")
    assert status == 1 and len(err.strip().splitlines()) == 1, err
    assert "top_erl.policy_start (10)" in err and "train.iterations (6)" in err and not out.exists()


def test_top_erl_policy_waiting_for_a_full_batch_past_the_last_iteration_is_refused(tmp_path) -> None:
    # 16 episodes per iteration fill a batch of 64 at iteration 4: iterations 3 never update the policy
    cfg = load_rl_config(BANDIT_TOP_ERL, ["train.iterations=3", "top_erl.policy_start=1", "top_erl.batch_size=64"])
    with pytest.raises(ValueError, match=r"top_erl\.batch_size \(64\).*env\.episodes \(16\).*train\.iterations \(3\)"):
        top_erl.train(cfg, tmp_path / "run")
    # iterations 0 only evaluates the initial policy (an --init model as it is): allowed
    check_top_erl_schedule(load_rl_config(BANDIT_TOP_ERL, ["train.iterations=0"]))


# -- item 10: env ids that are not episodic mpil envs ----------------------------------------------------------------
@pytest.mark.parametrize("env_id, says", [("mpil/Nope-v0", "is not a registered environment"),
                                          ("CartPole-v1", "is not an episodic mpil env")])
def test_a_bad_env_id_is_one_line_naming_env_id(tmp_path, capsys, env_id: str, says: str) -> None:
    out = tmp_path / "run"
    status, err = finetune(capsys, "tce", BANDIT, out, f"env.id={env_id}")
    assert status == 1 and len(err.strip().splitlines()) == 1, err
    assert err.startswith(f"mpil: error: --set env.id={env_id}: env.id '{env_id}' {says}")
    assert "mpil/BoxPushingDense-v0" in err
    assert not out.exists() and not list(tmp_path.iterdir())  # checked before the run folder and its lock


# -- item 11: values that pass validation and crash later ------------------------------------------------------------
@pytest.mark.parametrize("value", ["1000", "inf"])
def test_a_huge_initial_std_is_refused(value: str) -> None:
    with pytest.raises(ValueError, match=rf"policy\.init_std must be .*got {value}"):
        load_rl_config(BANDIT, [f"policy.init_std={value}"])


@pytest.mark.parametrize("key", ["train.lr", "critic.lr"])
def test_a_learning_rate_above_one_is_refused(key: str) -> None:
    with pytest.raises(ValueError, match=rf"{key} must be in \(0, 1\], got 2"):
        load_rl_config(BANDIT, [f"{key}=2"])


def test_a_failed_projection_stops_the_run_naming_train_lr(tmp_path) -> None:
    """lr 1 passes the range check; on box pushing the policy's first update breaks the KL projection (a
    RuntimeError inside the iteration), which must stop the run in one line naming train.lr."""
    out = tmp_path / "run"
    cfg = load_rl_config(BOX_TCE, [*TINY_BOX, "train.lr=1", "train.epochs=50", "env.workers=1", "train.iterations=3"])
    with pytest.raises(DivergedError, match=r"^iteration 1: .*train\.lr") as info:
        train_tce(cfg, out)
    assert "\n" not in str(info.value)
    assert load_checkpoint(out / "checkpoints" / "last.pt")["iteration"] == 0  # the last good checkpoint is kept


def test_a_non_finite_loss_or_a_failed_factorisation_names_the_likely_key() -> None:
    """The divergence guard's message names the setting to change (the critic's lr for its loss), and a numerical
    failure inside an update (here a Cholesky factorisation, or a non-finite policy output before the trust-region
    projection) becomes the same one-line error."""
    from mpil.models import ParamGaussian
    from mpil.rl.projections import project_policy
    from mpil.rl.session import check, numerics

    cfg = load_rl_config(BANDIT, ["train.iterations=1", "train.progress=false"])
    with pytest.raises(DivergedError, match=r"^iteration 3: the critic loss is nan.*critic\.lr"):
        check(cfg, "critic loss", float("nan"), 3)
    with pytest.raises(DivergedError, match=r"^iteration 3: the policy loss is inf.*train\.lr"):
        check(cfg, "policy loss", float("inf"), 3)
    with pytest.raises(DivergedError, match=r"^iteration 4: the pair likelihood failed \(.*\); stopped, the last "
                                            r"good checkpoint is kept \(likely cause: train\.lr = 0\.001\)$"):
        with numerics(cfg, 4, "the pair likelihood"):
            torch.linalg.cholesky(-torch.eye(2))
    old = ParamGaussian(torch.zeros(2, 3), torch.eye(3))
    with pytest.raises(DivergedError, match=r"^iteration 5: the trust-region projection failed \(the policy's output "
                                            r"is not finite\); stopped.*train\.lr = 0\.001\)$"):
        with numerics(cfg, 5, "the trust-region projection"):
            project_policy(ParamGaussian(torch.full((2, 3), float("nan")), torch.eye(3)), old, cfg.projection)


# -- item 14: seeds numpy does not take --------------------------------------------------------------------------------
@pytest.mark.parametrize("value", ["-1", str(2**32)])
def test_a_seed_out_of_range_is_refused(tmp_path, capsys, value: str) -> None:
    with pytest.raises(ValueError, match=rf"train\.seed must be in \[0, 2\*\*32\), got {value}"):
        load_rl_config(BANDIT, [f"train.seed={value}"])
    status, err = finetune(capsys, "tce", BANDIT, tmp_path / "run", f"train.seed={value}")
    assert status == 1 and "train.seed" in err and not (tmp_path / "run").exists()


# -- item 15: Ctrl-C with rollout workers ---------------------------------------------------------------------------
def test_ctrl_c_with_rollout_workers_is_one_line(tmp_path) -> None:
    """SIGINT to the whole process group (what a terminal's Ctrl-C does) while two workers run episodes: the
    workers stay quiet, the main process says "interrupted" and exits 130."""
    out = tmp_path / "run"
    args = [sys.executable, "-m", "cli", "finetune", "--algo", "tce", "--config", str(BOX_TCE), "--out", str(out)]
    for item in (*TINY_BOX, "env.episodes=8", "env.workers=2"):  # collects much longer than the updates
        args += ["--set", item]
    proc = subprocess.Popen(args, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=default_sigint)
    try:
        deadline = time.monotonic() + 300
        while not (out / "checkpoints" / "last.pt").exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        assert proc.poll() is None, proc.communicate()[1]
        time.sleep(1.0)  # into iteration 1: the workers are running its episodes
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err and len(err.strip().splitlines()) <= 3, err

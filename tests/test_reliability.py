"""Bad input never ends in a traceback: each case a skeptical user tried, as a test.

Every refusal is one line on stderr naming the file (and where it can, the task and the
field) with exit status 2, and writes nothing. The property-based fuzz test at the end
mutates the shipped examples and generated products at random.
"""

from __future__ import annotations

import json
import math
import os
import pickle
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import matplotlib.image
import pytest
import torch
import yaml

from helpers.command import hrcd as run_hrcd
from helpers.procs import alive, descendants
from hrcd import generate, load_product
from hrcd.learn.loop import CHECKPOINT_VERSION
from hrcd.product import MAX_DURATION, ProductError

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "examples" / "ms372p5s_module.yaml"


def hrcd(*args: str) -> tuple[int, str, str]:
    """Run the command line in this process: (exit status, stdout, stderr)."""
    r = run_hrcd(*args)
    return r.returncode, r.stdout, r.stderr


def refused(result: tuple[int, str, str], *needles: str) -> None:
    code, _, err = result
    assert code == 2, err
    assert err.count("\n") == 1 and err.startswith("hrcd: error: "), err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in err, err


def paper_with(tmp_path: Path, text: str, old: str, new: str) -> Path:
    assert old in text
    path = tmp_path / "p.yaml"
    path.write_text(text.replace(old, new, 1))
    return path


# ------------------------------------------------------------------- product files
PAPER_TEXT = PAPER.read_text()


@pytest.mark.parametrize(
    ("old", "new", "needle"),
    [
        ("base_cost: 2", "base_cost: .inf", "finite"),
        ("base_cost: 2", "base_cost: 1e400", "finite"),
        ("base_cost: 2", "base_cost: 1e308", "less than or equal"),
        ("base_cost: 2", "base_cost: 1e300", "less than or equal"),
        ("time_cost: 2.0", "time_cost: .inf", "finite"),
        ("{beta: 1, duration: 2}", "{beta: 1, duration: 2, cost: .inf}", "finite"),
        ("{beta: 1, duration: 2}", "{beta: 1, duration: 2, cost: 1e400}", "finite"),
        ("duration: 2}", "duration: 9223372036854775808}", "less than or equal"),
        ("screws: 2", "screws: 9223372036854775808", "less than or equal"),
        (
            "duration: 2}",
            f"duration: {MAX_DURATION + 1}}}",
            f"less than or equal to {MAX_DURATION}",
        ),
        ("duration: 2}", "duration: 1000000}", "less than or equal"),
        ("level: 1", "level: true", "valid integer"),
        ("level: 1", 'level: "1"', "valid integer"),
        ("level: 1", "level: 1:30", "valid integer"),  # YAML 1.1 would read 90
        ("step_seconds: 10.0", "step_seconds: .inf", "finite"),
        ("step_seconds: 10.0", "step_seconds: 1e-320", "greater than or equal"),
        ("id: remove_upper_cover", "id: ..", "field 'id'"),
        ("id: remove_upper_cover", "id: '-'", "field 'id'"),
        ("id: remove_upper_cover", "id: --help", "field 'id'"),
        ("base_cost: 2", "base_cost: 1" + "0" * 5000, "digits"),
    ],
)
def test_out_of_range_and_loose_values_are_refused(
    tmp_path: Path, old: str, new: str, needle: str
) -> None:
    path = paper_with(tmp_path, PAPER_TEXT, old, new)
    for command in ("validate", "solve", "render"):
        refused(hrcd(command, str(path)), str(path), needle)


def test_a_duplicated_key_is_refused_not_the_last_one_taken(tmp_path: Path) -> None:
    text = PAPER_TEXT.replace(
        "human: {beta: 1, duration: 2}", "human: {beta: 1, duration: 2, beta: 5}", 1
    )
    assert text != PAPER_TEXT
    path = tmp_path / "dup.yaml"
    path.write_text(text)
    refused(hrcd("solve", str(path)), "duplicate key 'beta'", "line ")


def test_yaml_12_scalars(tmp_path: Path) -> None:
    """yes/on stay text, 012 is twelve, 0x1f and 0o17 are numbers, .inf is a float."""
    from hrcd.product.yaml12 import _Yaml12Loader

    doc = "a: yes\nb: on\nc: 012\nd: 0x1f\ne: 0o17\nf: .inf\ng: true\nh: 1:30\ni: -3\nj: 2.5e1"
    data = yaml.load(doc, Loader=_Yaml12Loader)
    assert data == {
        "a": "yes",
        "b": "on",
        "c": 12,
        "d": 31,
        "e": 15,
        "f": float("inf"),
        "g": True,
        "h": "1:30",
        "i": -3,
        "j": 25.0,
    }


def test_deep_nesting_huge_and_endless_files(tmp_path: Path) -> None:
    deep = tmp_path / "deep.yaml"
    deep.write_text("name: x\ntasks: " + "[" * 500 + "]" * 500 + "\n")
    refused(hrcd("validate", str(deep)), "nested too deeply")
    big = tmp_path / "big.yaml"
    big.write_bytes(b"name: x\n" + b"#" * (9 * 2**20))
    refused(hrcd("validate", str(big)), "larger than 8 MiB")
    refused(hrcd("validate", "/dev/zero"), "/dev/zero", "larger than")
    binary = tmp_path / "bin.yaml"
    binary.write_bytes(b"\xff\xfe\x00name")
    refused(hrcd("validate", str(binary)), "not UTF-8")


def test_a_yaml_error_without_a_position_reads_cleanly(tmp_path: Path) -> None:
    path = tmp_path / "p.yaml"
    path.write_text("name: [unclosed\n")
    with pytest.raises(ProductError) as info:
        load_product(path)
    assert f"{path}::" not in str(info.value) and "YAML syntax error" in str(info.value)


def test_bad_option_values_are_one_line() -> None:
    for value in ("-1", "nan", "inf"):
        refused(hrcd("solve", str(PAPER), "--time-limit", value), "--time-limit")
    refused(hrcd("solve", str(PAPER), "--bogus"), "No such option")
    refused(hrcd("frobnicate"), "No such command")


def test_generated_files_have_ordinary_permissions(tmp_path: Path) -> None:
    out = tmp_path / "g.yaml"
    assert hrcd("generate", "5", "--out", str(out))[0] == 0
    assert out.stat().st_mode & 0o777 == 0o666 & ~_umask()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_large_grids_render_at_a_bounded_size(tmp_path: Path) -> None:
    product = tmp_path / "g.yaml"
    product.write_text(yaml.safe_dump(generate(1000, "layered", 1).to_dict()))
    png = tmp_path / "g.png"
    assert hrcd("render", str(product), "--out", str(png))[0] == 0
    h, w = matplotlib.image.imread(png).shape[:2]
    assert max(h, w) <= 3000


# ------------------------------------------------------------------------- training
def test_a_product_with_zero_optimum_trains(tmp_path: Path) -> None:
    from hrcd.learn import train

    data = generate(3, "dag", 1).to_dict()
    data["time_cost"] = 0.0
    for t in data["tasks"]:
        for role in ("human", "robot"):
            if t[role] is not None:
                t[role]["cost"] = 0.0
    from hrcd import parse_product

    result = train(parse_product(data), "qmix", episodes=32, num_envs=8, eval_interval=16)
    assert result.optimum == 0
    # every finished plan costs 0 as well: a gap of 0, not a division by zero; NaN: no plan
    assert all(m["gap"] == 0.0 or math.isnan(m["gap"]) for m in result.metrics)
    assert result.gap in (0.0, None)


def test_training_that_would_not_fit_in_memory_is_refused_before_allocating(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("HRCD_MEMORY_GIB", "0.01")
    out = tmp_path / "run"
    refused(
        hrcd("train", str(PAPER), "--episodes", "16", "--out", str(out)),
        "training would need about",
        "HRCD_MEMORY_GIB",
    )
    assert sorted(f.name for f in out.iterdir()) == [".lock"]  # nothing else written


# ------------------------------------------------------------------ run directories
def _copy(run: Path, tmp_path: Path) -> Path:
    dest = tmp_path / "copy"
    shutil.copytree(run, dest, ignore=shutil.ignore_patterns(".lock", "report.html"))
    return dest


def _damage_checkpoint(run: Path, how: str) -> None:
    ckpt = run / "checkpoint.pt"
    if how == "truncated":
        ckpt.write_bytes(ckpt.read_bytes()[:300])
    elif how == "empty":
        ckpt.write_bytes(b"")
    elif how == "pickle":

        class Evil:
            def __reduce__(self) -> tuple[Any, ...]:
                return (os.system, ("touch pwned",))

        ckpt.write_bytes(pickle.dumps(Evil()))
    elif how in ("another-version", "no-format"):
        state = torch.load(ckpt, weights_only=True)
        if how == "no-format":
            del state["format"]
        state["version"] = 99
        torch.save(state, ckpt)
    elif how == "other-product":
        other = run / "product.yaml"
        other.write_text(yaml.safe_dump(generate(7, "dag", 9).to_dict()))


@pytest.mark.parametrize(
    "how", ["truncated", "empty", "pickle", "another-version", "no-format", "other-product"]
)
def test_damaged_or_mismatched_checkpoints(finished_run: Path, tmp_path: Path, how: str) -> None:
    run = _copy(finished_run, tmp_path)
    _damage_checkpoint(run, how)
    commands = [("plan", str(run)), ("train", "--resume", str(run))]
    if how == "other-product":
        (run / "plan.json").write_text(
            json.dumps({"schedule": [{"task": "t00", "role": "human", "start": 0, "end": 1}] * 2})
        )
        commands.append(("report", str(run)))
    for args in commands:
        code, _, err = hrcd(*args)
        refused((code, "", err), "checkpoint.pt" if how != "other-product" else str(run))
        if how == "another-version":
            assert f"checkpoint version 99, expected {CHECKPOINT_VERSION}" in err
        assert "weights_only=False" not in err
    assert not Path("pwned").exists() and not (run / "pwned").exists()


@pytest.mark.parametrize(
    ("name", "content", "needle"),
    [
        ("metrics.csv", "episode,gap\n16,big\n", "metrics.csv: line 2"),
        ("metrics.csv", "episode,gap\n16\n", "wrong number of fields"),
        ("metrics.csv", "episode,gap\n16,0.1,7\n", "wrong number of fields"),
        ("metrics.csv", b"\x00\xff\x13binary", "metrics.csv"),
        ("result.json", '{"gap": "big"}', "result.json: no 'algo'"),
        ("result.json", "GAP-BIG", "'gap' has the wrong type"),
        ("result.json", "[1, 2]", "expected a JSON object"),
        ("config.json", "not json", "config.json"),
        (
            "plan.json",
            '{"schedule": [{"task": "zz", "role": "human", "start": 0, "end": 1}]}',
            "plan.json",
        ),
        ("rollout.json", '{"actions": [[7, 0]], "cost": 1, "max_steps": 5}', "rollout.json"),
        ("product.yaml", "name: [", "product.yaml"),
    ],
)
def test_damaged_run_files(
    finished_run: Path,
    tmp_path: Path,
    name: str,
    content: str | bytes,
    needle: str,
) -> None:
    run = _copy(finished_run, tmp_path)
    path = run / name
    if content == "GAP-BIG":  # the real file with one value of the wrong type
        data = json.loads(path.read_text())
        content = json.dumps({**data, "gap": "big"})
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    refused(hrcd("report", str(run)), needle)
    assert not (run / "report.html").exists()


def test_resume_into_an_unwritable_directory(finished_run: Path, tmp_path: Path) -> None:
    if os.geteuid() == 0:  # root writes anywhere: make the directory a read-only mount stand-in
        run = _copy(finished_run, tmp_path)
        (run / ".lock").mkdir()  # the lock cannot be created: the same error path
    else:
        run = _copy(finished_run, tmp_path)
        run.chmod(0o500)
    refused(hrcd("train", "--resume", str(run)))


def test_train_over_an_existing_run_needs_resume_or_overwrite(
    finished_run: Path, tmp_path: Path
) -> None:
    run = _copy(finished_run, tmp_path)
    before = (run / "metrics.csv").read_text()
    product = run / "product.yaml"
    refused(hrcd("train", str(product), "--out", str(run), "--episodes", "16"), "--overwrite")
    assert (run / "metrics.csv").read_text() == before and (run / "result.json").exists()
    code, _, err = hrcd("train", str(product), "--out", str(run), "--episodes", "16", "--overwrite")
    assert code == 0, err
    assert json.loads((run / "result.json").read_text())["episodes"] == 16


def _default_sigint() -> None:
    # A shell without job control starts background commands with SIGINT ignored, and a
    # Python started that way keeps ignoring it: the suite run as `make test &` would then
    # test nothing but that. The command under test gets the disposition a terminal gives.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start(*args: str, log: Path) -> subprocess.Popen[str]:
    """``hrcd ARGS`` in its own session, its output going to ``log`` (a pipe nobody reads
    until the end would block it once full)."""
    with log.open("w") as out:
        return subprocess.Popen(
            [sys.executable, "-m", "hrcd.cli", *args],
            stdout=out,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
            preexec_fn=_default_sigint,
        )


def _wait_for(predicate: Any, seconds: float = 60.0) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if predicate():
            return
        time.sleep(0.1)
    raise AssertionError("timed out waiting")


@pytest.mark.slow
def test_a_second_writer_fails_at_once_with_the_owners_pid(tmp_path: Path) -> None:
    out = tmp_path / "run"
    first = _start("train", str(PAPER), "--out", str(out), "--seconds", "60", log=tmp_path / "log")
    try:
        _wait_for(lambda: (out / ".lock").exists() and (out / ".lock").read_text().strip())
        refused(hrcd("train", str(PAPER), "--out", str(out)), f"in use by process {first.pid}")
    finally:
        first.kill()
        first.wait()


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_stopping_compare_stops_every_process_it_started(
    tmp_path: Path, sig: signal.Signals
) -> None:
    out = tmp_path / "cmp"
    log = tmp_path / "compare.log"
    parent = _start(
        "compare",
        str(PAPER),
        "--algos",
        "qmix",
        "--seeds",
        "2",
        "--jobs",
        "2",
        "--out",
        str(out),
        log=log,
    )
    seen: set[int] = set()
    try:

        def workers_training() -> bool:
            seen.update(descendants(parent.pid))
            return len(list(out.glob("runs/*/metrics.csv"))) >= 1

        _wait_for(workers_training, 120)
        assert seen, "compare started no worker processes"
        parent.send_signal(sig)
        try:
            parent.wait(timeout=60)
        except subprocess.TimeoutExpired:
            tail = log.read_text()[-3000:]
            raise AssertionError(f"compare still running; its output:\n{tail}") from None
        _wait_for(lambda: not any(alive(p) for p in seen), 30)
    finally:
        for p in seen | {parent.pid}:
            if alive(p):
                os.kill(p, signal.SIGKILL)
    assert parent.returncode != 0


@pytest.mark.slow
def test_compare_into_an_existing_directory_keeps_finished_runs(tmp_path: Path) -> None:
    out = tmp_path / "cmp"
    args = [
        "compare",
        str(PAPER),
        "--algos",
        "dqn",
        "--seeds",
        "1",
        "--episodes",
        "32",
        "--out",
        str(out),
    ]
    assert hrcd(*args)[0] == 0
    metrics = out / "runs" / "dqn-seed0" / "metrics.csv"
    stamp = metrics.stat().st_mtime_ns
    code, out_text, _ = hrcd(*args[:4], "--seeds", "2", *args[6:])
    assert code == 0 and "keeping 1 finished runs, training 1" in " ".join(out_text.split())
    assert metrics.stat().st_mtime_ns == stamp  # not retrained
    assert (out / "runs" / "dqn-seed1" / "result.json").exists()
    refused(hrcd(*args[:6], "--episodes", "48", "--out", str(out)), "another budget")
    assert hrcd(*args, "--overwrite")[0] == 0
    assert not (out / "runs" / "dqn-seed1").exists()
    # the settings every run shares: kept runs must have them too
    refused(hrcd(*args, "--set", "lr=0.001"), "other settings (lr)")
    recipe = ("--recipe", "thorough", "--set", "plan_samples=2")
    assert hrcd(*args, *recipe, "--overwrite")[0] == 0
    config = json.loads((out / "runs" / "dqn-seed0" / "config.json").read_text())
    assert (config["budget_factor"], config["plan_samples"], config["lr"]) == (1.5, 2, 0.002)
    budget = json.loads((out / "compare.json").read_text())["budget"]
    assert (budget["recipe"], budget["settings"]) == ("thorough", {"plan_samples": 2})
    refused(hrcd(*args), "other settings (budget_factor, plan_samples)")


def test_the_checkpoint_loader_is_weights_only(finished_run: Path) -> None:
    state = torch.load(finished_run / "checkpoint.pt", weights_only=True)
    assert {"config", "agent", "counters", "setup"} <= state.keys()


# ------------------------------------------------------------------- settings and options
@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (
            ("plan", "--generalist", "--product", str(PAPER), "--samples", "100000000"),
            "'--samples'",
        ),
        (("train", str(PAPER), "--set", "plan_samples=100000000"), "plan_samples must be"),
        (("train", str(PAPER), "--set", "batch_size=0"), "batch_size must be an integer from 1"),
        (("train", str(PAPER), "--set", "lr=1e308"), "lr must be a number in (0, 1], got 1e+308"),
        (("train", str(PAPER), "--set", "batch_size=600"), "at most buffer_size (500)"),
        (("train", str(PAPER), "--set", "seed=-1"), "seed must be an integer from 0"),
        (("train", str(PAPER), "--episodes", "10000001"), "'--episodes'"),
        (("compare", str(PAPER), "--seeds", "1001"), "'--seeds'"),
        (("compare", str(PAPER), "--set", "seed=3"), "per run by the comparison: use --seeds"),
        (("compare", str(PAPER), "--recipe", "nope"), "--recipe: no recipe 'nope'"),
        (("compare", str(PAPER), "--set", "lr=2"), "--set 'lr=2': lr must be a number in (0, 1]"),
        (("generate", "1001"), "'n_tasks'"),
        (("solve", str(PAPER), "--time-limit", "nan"), "'--time-limit'"),
        (("solve", str(PAPER), "--expected", "--fail-scale", "inf"), "'--fail-scale'"),
    ],
)
def test_settings_and_options_out_of_range_are_one_line_and_write_nothing(
    args: tuple[str, ...], needle: str, tmp_path: Path
) -> None:
    out = tmp_path / "run"
    extra = ("--out", str(out)) if args[0] in ("train", "compare") else ()
    refused(hrcd(*args, *extra), needle)
    assert not out.exists()


def test_a_failure_scale_with_an_episode_budget_trains_that_budget(tmp_path: Path) -> None:
    """``--fail-scale`` doubles the default budget and ε schedule; a budget given with
    ``--set episodes=N`` stays N."""
    product = tmp_path / "p.yaml"
    product.write_text(yaml.safe_dump(generate(4, "layered", 2, fail_prob=0.2).to_dict()))
    run = tmp_path / "run"
    code, _, err = hrcd(
        "train", str(product), "--fail-scale", "4", "--set", "episodes=32", "--out", str(run)
    )
    assert code == 0, err
    config = json.loads((run / "config.json").read_text())
    config = config.get("config", config)
    assert config["episodes"] == 32 and config["train_failures"] is True
    assert config["epsilon_anneal_episodes"] == 2 * 2000  # the doubled default schedule
    assert json.loads((run / "result.json").read_text())["episodes"] == 32  # 2 × 16 envs
    assert "every fail_prob × 4" in (run / "product.yaml").read_text()


def test_the_rollouts_of_a_sampled_plan_are_in_the_memory_check(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """4,096 rollouts of the paper module need some 70 MiB: under a 10 MiB limit the plan
    is refused before they are allocated, naming the setting; 64 fit."""
    monkeypatch.setenv("HRCD_MEMORY_GIB", "0.01")
    args = ("plan", "--generalist", "--product", str(PAPER), "--samples")
    refused(hrcd(*args, "4096"), "4,096 rollouts", "plan_samples, hrcd plan --samples")
    assert hrcd(*args, "64")[0] == 0
    refused(
        hrcd("train", str(PAPER), "--set", "plan_samples=4096", "--out", str(tmp_path / "r")),
        "lower TrainConfig.buffer_size, episode_limit or plan_samples",
    )
    assert not (tmp_path / "r").exists() or sorted(p.name for p in (tmp_path / "r").iterdir()) == [
        ".lock"
    ]


# --------------------------------------------------------------------- the fuzz test
FUZZ_CASES = {
    "product files": 48,
    "state files": 40,
    "sweep files": 40,
    "spreadsheets": 40,
    "plan files": 24,
    "--set settings": 8,
    "options": 12,
    "run directories": 20,
    "station files": 16,
    "line files": 30,
    ".alb files": 30,
    "line plan files": 20,
    "station HTTP": 90,
    "team station HTTP": 45,
    "station HTTP by role": 40,
    "station OPC UA": 24,
}
"""Cases per surface in the suite (the long run: ``python tests/helpers/fuzzing.py --cases
1500``)."""


@pytest.mark.slow
def test_every_input_surface_fuzzed(
    finished_run: Path, tmp_path_factory: pytest.TempPathFactory
) -> None:
    """Every way into hrcd (tests/helpers/fuzzing.py): each case accepted, or refused in one line
    leaving files and the station's state as they were; never a crash or a hang (fixed
    seed)."""
    from helpers.fuzzing import SURFACES, TEAM_EXAMPLE, checker, fuzz
    from helpers.stations import Station

    assert set(FUZZ_CASES) == {name for name, _, _ in SURFACES}  # no surface left out
    tmp = tmp_path_factory.mktemp("fuzz")
    station = Station(tmp_path_factory.mktemp("station"), opcua=True)
    station.start()
    team_station = Station(tmp_path_factory.mktemp("team-station"), TEAM_EXAMPLE)
    team_station.start()
    try:
        for name, strategy, _ in SURFACES:
            work = tmp / name.strip("-").replace(" ", "-")
            work.mkdir()
            check = checker(name, work, finished_run, station, team_station)
            counts, crashes = fuzz(name, strategy, FUZZ_CASES[name], check)
            assert not crashes, crashes[:3]
            assert counts["hung"] == 0, name
            assert counts["refused"] > 0, (name, counts)  # the surface was exercised
    finally:
        station.kill(signal.SIGTERM)
        team_station.kill(signal.SIGTERM)


def test_the_documented_setting_ranges_are_the_enforced_ones() -> None:
    from dataclasses import fields

    from hrcd.learn.config import TrainConfig, setting_range

    doc = (ROOT / "docs" / "reliability.md").read_text()
    for f in fields(TrainConfig):
        words = setting_range(f.name).replace("'", "`")  # the doc quotes as Markdown does
        assert f"| `{f.name}` | {words} |" in doc, f.name


def test_names_with_brackets_and_control_characters_print_as_they_are(tmp_path: Path) -> None:
    """rich's markup never reads a user's path or name: '[/x]' is not a closing tag."""
    for name in ("x[/y].yaml", "x[bold]y.yaml"):
        code, _, err = hrcd("validate", str(tmp_path / name))
        assert code == 2 and err.count("\n") == 1 and name in err, err
    product = tmp_path / "p[bold]q.yaml"
    product.write_text(yaml.safe_dump(generate(3, "layered", 0).to_dict()))
    out = tmp_path / "[red]o.xlsx"
    code, _, err = hrcd("export", str(product), "--out", str(out))
    # the line may wrap at the terminal's width; the brackets are printed, not read as markup
    assert code == 0 and out.exists() and str(out) in "".join(err.split())
    state = tmp_path / "state.json"
    state.write_text(
        json.dumps({"time": 0, "cost": 0, "done": [], "active": [], "faulty": [], "\n": 1})
    )
    code, _, err = hrcd("solve", str(PAPER), "--from", str(state))
    assert code == 2 and err.count("\n") == 1 and "field '\\n'" in err, err

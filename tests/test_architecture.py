"""The layering holds at run time too: what loads torch, PettingZoo and the learner.

``lint-imports`` (in ``make lint``) checks the import graph statically; these tests run the
commands in fresh interpreters and look at ``sys.modules`` afterwards, which also catches
imports that a package's ``__init__`` or a third-party library makes on the way.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

PROBE = """
import sys
sys.argv = ["hrcd", *sys.argv[1:]]
from hrcd.cli import main
try:
    main()
except SystemExit as exc:
    code = exc.code
else:
    code = 0
print(json.dumps({"code": code, "loaded": sorted(m for m in WATCH if m in sys.modules)}))
"""
WATCH = ["torch", "hrcd.learn", "tensorboard"]


def probe(*args: str) -> dict[str, object]:
    code = f"import json\nWATCH = {WATCH!r}\n{PROBE}"
    r = subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, check=False
    )
    assert r.returncode == 0, r.stderr
    out: dict[str, object] = json.loads(r.stdout.strip().splitlines()[-1])
    return out


def test_validate_solve_render_simulate_import_no_torch(paper_path: Path, tmp_path: Path) -> None:
    for args in (
        ("validate", str(paper_path)),
        ("solve", str(paper_path), "--json"),
        ("render", str(paper_path)),
        ("render", str(paper_path), "--out", str(tmp_path / "g.png")),
        ("solve", str(paper_path), "--expected", "--json"),
        ("simulate", str(paper_path), "--episodes", "200", "--json"),
    ):
        got = probe(*args)
        assert got == {"code": 0, "loaded": []}, args


def test_report_of_a_run_imports_no_torch(finished_run: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    assert probe("report", str(run)) == {"code": 0, "loaded": []}
    html = (run / "report.html").read_text()
    # the rollout frames come from replaying the stored actions, not from the policy
    assert "The learned policy in the grid world" in html or not (run / "plan.json").exists()


def test_plan_loads_only_the_policy(finished_run: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """hrcd plan builds the agent network from the checkpoint: no trainer, no solver run."""
    import hrcd.learn.setup as setup
    from hrcd.learn.checkpoint import load_run
    from hrcd.learn.trainer import Trainer

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("loading a run must not solve or build a trainer")

    monkeypatch.setattr(setup, "solve", refuse)  # what solve_setup calls
    monkeypatch.setattr(Trainer, "__init__", refuse)
    _, plan, optimum = load_run(finished_run)
    assert optimum == json.loads((finished_run / "result.json").read_text())["optimum"]
    if (finished_run / "plan.json").exists():
        assert plan is not None and plan.to_json() == json.loads(
            (finished_run / "plan.json").read_text()
        )


def _python(code: str, env: dict[str, str] | None = None) -> str:
    """What ``code`` prints in a fresh interpreter."""
    r = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env
    )
    return r.stdout.strip()


def test_product_imports_no_grid_world() -> None:
    code = (
        "import sys, hrcd.product, hrcd.planning; "
        "print(sorted(m for m in ('pettingzoo', 'gymnasium', 'torch', 'hrcd.env') "
        "if m in sys.modules))"
    )
    assert _python(code) == "[]"


def test_the_facade_loads_the_env_and_learner_on_first_use() -> None:
    code = (
        "import sys, hrcd; a = 'pettingzoo' in sys.modules; hrcd.make_env; "
        "b = 'pettingzoo' in sys.modules; t = 'torch' in sys.modules; hrcd.train; "
        "print(a, b, t, 'torch' in sys.modules)"
    )
    assert _python(code).split() == ["False", "True", "False", "True"]


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["train", "no-such.yaml", "--algo", "ppo"], "--algo: expected one of qmix"),
        (["plan", "no-such-run"], "no-such-run: no checkpoint.pt"),
    ],
)
def test_a_mistyped_command_is_refused_before_torch_loads(args: list[str], says: str) -> None:
    """The command line checks ``--algo`` against the torch-free list of algorithms, and a
    run directory for its checkpoint, first: a typo is refused in the time it takes to
    start Python, not to load the learner."""
    code = (
        "import sys, atexit; atexit.register(lambda: print('torch' in sys.modules)); "
        f"sys.argv = ['hrcd', *{args!r}]; from hrcd.cli import main; main()"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 2 and says in r.stderr
    assert r.stdout.strip() == "False"


SPIN_PROBE = """
import os, sys
seen = []
class Watch:  # notes the setting at the moment torch is first looked for
    def find_spec(self, name, path=None, target=None):
        if name == "torch" and not seen:
            seen.append(os.environ.get("GOMP_SPINCOUNT"))
sys.meta_path.insert(0, Watch())
import hrcd.learn.modules
print(seen[0], "torch" in sys.modules)
"""


def test_torch_s_threads_spin_briefly_unless_the_environment_says_otherwise() -> None:
    """Importing any part of hrcd sets ``GOMP_SPINCOUNT`` before torch loads (libgomp
    reads it once, then): a training run's idle threads then sleep soon instead of
    spinning against another busy process. A value the user set is kept."""
    from hrcd.basics.limits import SPIN_COUNT

    env = {k: v for k, v in os.environ.items() if k != "GOMP_SPINCOUNT"}
    assert _python(SPIN_PROBE, env=env).split() == [SPIN_COUNT, "True"]
    kept = "import os, hrcd.basics.limits; print(os.environ['GOMP_SPINCOUNT'])"
    assert _python(kept, env={**env, "GOMP_SPINCOUNT": "77"}) == "77"

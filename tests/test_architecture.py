"""The layering holds at run time too: what loads torch, PettingZoo and the learner.

``lint-imports`` (in ``make lint``) checks the import graph statically; these tests run the
commands in fresh interpreters and look at ``sys.modules`` afterwards, which also catches
imports that a package's ``__init__`` or a third-party library makes on the way.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from hrcd import generate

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


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small finished run directory (trained here, in the test process)."""
    from hrcd.learn.training import run_training

    tmp = tmp_path_factory.mktemp("run")
    product = tmp / "p.yaml"
    product.write_text(json.dumps(generate(4, "layered", 2).to_dict()))
    run = tmp / "run"
    run_training(generate(4, "layered", 2), product, run, episodes=32, num_envs=8, eval_interval=8)
    return run


def test_validate_solve_render_import_no_torch(paper_path: Path, tmp_path: Path) -> None:
    for args in (
        ("validate", str(paper_path)),
        ("solve", str(paper_path), "--json"),
        ("render", str(paper_path)),
        ("render", str(paper_path), "--out", str(tmp_path / "g.png")),
    ):
        got = probe(*args)
        assert got == {"code": 0, "loaded": []}, args


def test_report_of_a_run_imports_no_torch(trained: Path) -> None:
    assert probe("report", str(trained)) == {"code": 0, "loaded": []}
    html = (trained / "report.html").read_text()
    # the rollout frames come from replaying the stored actions, not from the policy
    assert "The learned policy in the grid world" in html or not (trained / "plan.json").exists()


def test_plan_loads_only_the_policy(trained: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """hrcd plan builds the agent network from the checkpoint: no trainer, no solver run."""
    import hrcd.learn.training as training
    from hrcd.learn.loop import Trainer

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("loading a run must not solve or build a trainer")

    monkeypatch.setattr(training, "solve", refuse)
    monkeypatch.setattr(Trainer, "__init__", refuse)
    _, plan, optimum = training.load_run(trained)
    assert optimum == json.loads((trained / "result.json").read_text())["optimum"]
    if (trained / "plan.json").exists():
        assert plan is not None and plan.to_json() == json.loads(
            (trained / "plan.json").read_text()
        )


def test_product_imports_no_grid_world() -> None:
    code = (
        "import sys, hrcd.product, hrcd.solver, hrcd.schedule; "
        "print(sorted(m for m in ('pettingzoo', 'gymnasium', 'torch', 'hrcd.env') "
        "if m in sys.modules))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.strip() == "[]"


def test_the_facade_loads_the_env_and_learner_on_first_use() -> None:
    code = (
        "import sys, hrcd; a = 'pettingzoo' in sys.modules; hrcd.make_env; "
        "b = 'pettingzoo' in sys.modules; t = 'torch' in sys.modules; hrcd.train; "
        "print(a, b, t, 'torch' in sys.modules)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.split() == ["False", "True", "False", "True"]

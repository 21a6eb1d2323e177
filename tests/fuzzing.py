"""A mutation fuzzer for hrcd's inputs: product files and run directories.

Product cases start from the shipped examples or a generated product and apply one to four
mutations: a value replaced (by huge, tiny, non-finite, negative, textual, boolean, nested
or missing values), a key deleted or added, a task duplicated, or the YAML text itself cut
or spliced. Run-directory cases damage one file of a finished run (cut short, bytes
flipped, emptied, or replaced by JSON of the wrong shape).

Each case runs the commands a user would (``validate``, ``solve --time-limit``, ``render``;
``report`` and ``plan`` for run directories) and is *accepted* (exit 0, a finite objective
for solve), *refused* (exit 2, exactly one line on stderr) or *crashed* (anything else: a
traceback, a second line, another status). A case that runs past its alarm is *hung*.

    python tests/fuzzing.py --cases 1000      # prints the counts (the closing-note figures)

``tests/test_reliability.py`` runs the same cases under hypothesis with a fixed seed.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import shutil
import signal
import sys
import tempfile
from collections import Counter
from pathlib import Path
from typing import Any

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = [ROOT / "examples" / "ms372p5s_module.yaml", ROOT / "examples" / "pack_top_cover.yaml"]

VALUES = st.one_of(
    st.sampled_from(
        [
            math.inf,
            -math.inf,
            math.nan,
            1e308,
            1e300,
            -1,
            0,
            0.5,
            1e-320,
            2**63,
            10**40,
            99,
            1000,
            1001,
            True,
            False,
            None,
            "",
            "1",
            "1:30",
            "..",
            "-",
            "--help",
            "yes",
            "\x00",
            "é" * 300,
        ]
    ),
    st.integers(-(10**20), 10**20),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
    st.lists(st.integers(0, 3), max_size=3),
    st.dictionaries(st.text(max_size=3), st.integers(0, 9), max_size=2),
)


def _paths(node: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [prefix]
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _paths(v, (*prefix, i))
    return out


@st.composite
def product_texts(draw: st.DrawFn) -> str:
    """The text of a mutated product file."""
    from hrcd import generate

    source = draw(st.sampled_from(["paper", "cover", "layered", "dag"]))
    if source in ("paper", "cover"):
        doc = yaml.safe_load(EXAMPLES[source == "cover"].read_text())
    else:
        n = draw(st.integers(1, 12))
        doc = generate(n, source, draw(st.integers(0, 99)), fail_prob=0.2).to_dict()  # type: ignore[arg-type]
    for _ in range(draw(st.integers(1, 4))):
        paths = _paths(doc)[1:]
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        key = path[-1]
        action = draw(st.sampled_from(["set", "set", "delete", "add", "duplicate"]))
        if action == "set":
            parent[key] = draw(VALUES)
        elif action == "delete":
            del parent[key]
        elif action == "add" and isinstance(parent, dict):
            parent[draw(st.text(min_size=1, max_size=6))] = draw(VALUES)
        elif action == "duplicate" and isinstance(parent, list):
            parent.append(copy.deepcopy(parent[key]))
    try:
        text = yaml.safe_dump(doc, allow_unicode=True)
    except (yaml.YAMLError, ValueError, OverflowError):
        text = json.dumps(doc, default=str)
    if draw(st.integers(0, 3)) == 0:  # damage the text itself
        cut = draw(st.integers(0, len(text)))
        splice = draw(
            st.sampled_from(
                [
                    "",
                    "[",
                    ":",
                    "\t",
                    "- {",
                    "&a *a",
                    "!!python/object:os.system",
                    "\n" * 3,
                    "key: v\nkey: w\n",
                ]
            )
        )
        text = text[:cut] + splice + text[cut + draw(st.integers(0, 20)) :]
    return text


RUN_FILES = [
    "metrics.csv",
    "result.json",
    "config.json",
    "plan.json",
    "best_plan.json",
    "rollout.json",
    "optimum.json",
    "product.yaml",
    "checkpoint.pt",
]


@st.composite
def run_damage(draw: st.DrawFn) -> tuple[str, str, bytes | None]:
    """(file, how, bytes): which file of a finished run to damage and with what."""
    name = draw(st.sampled_from(RUN_FILES))
    how = draw(st.sampled_from(["cut", "flip", "empty", "json", "delete"]))
    payload: bytes | None = None
    if how == "json":
        payload = json.dumps(
            draw(
                st.one_of(
                    VALUES.filter(lambda v: not isinstance(v, float) or math.isfinite(v)),
                    st.dictionaries(
                        st.sampled_from(
                            ["gap", "optimum", "algo", "seed", "actions", "schedule", "episodes"]
                        ),
                        VALUES,
                        max_size=4,
                    ),
                )
            ),
            default=str,
        ).encode()
    elif how == "cut":
        payload = draw(st.integers(0, 4000)).to_bytes(4, "little")
    elif how == "flip":
        payload = bytes(draw(st.lists(st.integers(0, 255), min_size=1, max_size=8)))
    return name, how, payload


def apply_damage(run: Path, damage: tuple[str, str, bytes | None]) -> None:
    name, how, payload = damage
    path = run / name
    if not path.exists():
        return
    data = path.read_bytes()
    if how == "delete":
        path.unlink()
    elif how == "empty":
        path.write_bytes(b"")
    elif how == "cut" and payload is not None:
        path.write_bytes(data[: int.from_bytes(payload, "little") % (len(data) + 1)])
    elif how == "flip" and payload is not None and data:
        b = bytearray(data)
        for i, x in enumerate(payload):
            b[(x * 7919 + i * 104729) % len(b)] ^= x or 1
        path.write_bytes(bytes(b))
    elif how == "json" and payload is not None:
        path.write_bytes(payload)


class HungError(Exception):
    pass


def _alarm(signum: int, frame: Any) -> None:
    raise HungError


def run_cli(args: list[str], seconds: int = 60) -> tuple[int, str, str]:
    """The command line in this process with captured output (``command.hrcd``), given
    ``seconds`` before it counts as hung: (status, stdout, stderr)."""
    from command import hrcd

    previous = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(seconds)
    try:
        r = hrcd(*args)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    return r.returncode, r.stdout, r.stderr


def classify(args: list[str], solve_json: bool = False) -> str:
    """'accepted' or 'refused'; raises AssertionError for a crash (with what it printed)."""
    try:
        code, out, err = run_cli(args)
    except HungError:
        raise
    except Exception as exc:  # an exception out of main() is a crash
        raise AssertionError(f"{args}: {type(exc).__name__}: {exc}") from exc
    if code == 2:
        assert err.count("\n") == 1 and err.startswith("hrcd: error: "), (args, err)
        assert "Traceback" not in err, (args, err)
        return "refused"
    assert code == 0, (args, code, err[-2000:])
    if solve_json:
        assert math.isfinite(json.loads(out)["objective"]), (args, out)
    return "accepted"


def check_product(text: str, tmp: Path) -> str:
    path = tmp / "fuzz.yaml"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    outcomes = {
        classify(["validate", str(path)]),
        classify(["solve", str(path), "--time-limit", "5", "--json"], solve_json=True),
        classify(["render", str(path)]),
    }
    assert len(outcomes) == 1, (text[:500], outcomes)  # the file is good or bad for all
    return outcomes.pop()


def check_run(source: Path, damage: tuple[str, str, bytes | None], tmp: Path) -> str:
    run = tmp / "run"
    shutil.rmtree(run, ignore_errors=True)
    shutil.copytree(source, run, ignore=shutil.ignore_patterns(".lock", "report.html"))
    apply_damage(run, damage)
    classify(["plan", str(run), "--json"])  # never a crash (refused when no plan finishes)
    return classify(["report", str(run)])


def finished_run(tmp: Path) -> Path:
    from hrcd import generate, load_product
    from hrcd.learn.training import run_training

    product = tmp / "p.yaml"
    product.write_text(yaml.safe_dump(generate(4, "layered", 2).to_dict()))
    run = tmp / "finished"
    run_training(load_product(product), product, run, episodes=48, num_envs=8, eval_interval=8)
    return run


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument(
        "--cases", type=int, default=1000, help="product cases (and a third as many run cases)"
    )
    args = ap.parse_args()
    counts: Counter[tuple[str, str]] = Counter()
    crashes: list[str] = []
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        source = finished_run(tmp)

        def record(kind: str, fn: Any) -> None:
            try:
                counts[kind, fn()] += 1
            except HungError:
                counts[kind, "hung"] += 1
            except AssertionError as exc:
                counts[kind, "crashed"] += 1
                crashes.append(f"{kind}: {str(exc)[:300]}")

        @settings(
            max_examples=args.cases,
            derandomize=True,
            database=None,
            deadline=None,
            suppress_health_check=list(HealthCheck),
        )
        @given(text=product_texts())
        def products(text: str) -> None:
            record("product", lambda: check_product(text, tmp))

        @settings(
            max_examples=max(1, args.cases // 3),
            derandomize=True,
            database=None,
            deadline=None,
            suppress_health_check=list(HealthCheck),
        )
        @given(damage=run_damage())
        def runs(damage: tuple[str, str, bytes | None]) -> None:
            record("run directory", lambda: check_run(source, damage, tmp))

        products()
        runs()
    print(f"{'inputs':<15} {'cases':>6} {'refused':>8} {'accepted':>9} {'crashed':>8} {'hung':>5}")
    for kind in ("product", "run directory"):
        row = [counts[kind, o] for o in ("refused", "accepted", "crashed", "hung")]
        print(f"{kind:<15} {sum(row):>6} {row[0]:>8} {row[1]:>9} {row[2]:>8} {row[3]:>5}")
    for c in crashes[:10]:
        print("CRASH", c)


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT / "src"))
    main()

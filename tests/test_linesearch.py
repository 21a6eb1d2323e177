"""The one-worker line search: the compiled search against the Python search (the
reference), resumed in slices, and on published instances it proves."""

from __future__ import annotations

import random
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from hrcd import parse_product
from hrcd.planning import salbp, salbp_kernel
from hrcd.planning.linebounds import LineGraph, SalbpInstance
from hrcd.planning.lines import solve_line
from hrcd.planning.salbp_compiled import CompiledSearch
from hrcd.product.alb import read_alb

pytestmark = pytest.mark.skipif(not salbp_kernel.available(), reason="the fast extra")

GRAPHS = Path(__file__).resolve().parents[1] / "benchmarks" / "data" / "salbp" / "graphs"


def random_instance(rng: random.Random) -> tuple[SalbpInstance, int]:
    n = rng.randint(1, 16)
    durations = [rng.randint(1, 10) for _ in range(n)]
    preds = [sorted(rng.sample(range(i), rng.randint(0, min(i, 2)))) for i in range(n)]
    return SalbpInstance(durations, preds), max(durations) + rng.randint(0, 12)


def _published(graph: str) -> SalbpInstance:
    product = read_alb(GRAPHS / f"{graph}.alb")[0]
    durations = [t.human.duration for t in product.tasks if t.human is not None]
    return SalbpInstance(durations, product.predecessors)


def assert_a_line(g: LineGraph, masks: list[int], cycle: int) -> None:
    """Every task at one station, within the cycle, never before a predecessor."""
    at = {k: s for s, m in enumerate(masks) for k in range(g.n) if m >> k & 1}
    assert sorted(at) == list(range(g.n))
    assert sum(m.bit_count() for m in masks) == g.n
    for m in masks:
        assert sum(g.t[k] for k in range(g.n) if m >> k & 1) <= cycle
    for k in range(g.n):
        assert all(at[p] <= at[k] for p in g.preds[k])


def solved_instances(seed: int) -> Iterator[tuple[tuple[LineGraph, LineGraph], int, int, int]]:
    """300 random instances: both directions' graphs, the cycle, the greedy line's stations
    plus one, and the fewest stations as the Python search proves them."""
    rng = random.Random(seed)
    for _ in range(300):
        inst, cycle = random_instance(rng)
        graphs = (LineGraph(inst, False), LineGraph(inst, True))
        ceiling = len(salbp._greedy(graphs[0], cycle)) + 1
        ref = salbp._Search(graphs[0], cycle, ceiling, None)
        assert ref.run()
        yield graphs, cycle, ceiling, ref.best


def test_the_compiled_search_finds_the_fewest_stations_the_python_search_proves() -> None:
    """300 random instances, the compiled search from each end of the line, with
    Jackson's dominance and without: the Python search's fewest stations, both searches
    ending, every compiled line a line."""
    compared = 0
    for graphs, cycle, ceiling, fewest in solved_instances(7):
        g = graphs[0]
        for back_first in (False, True):
            for dominance in (True, False):
                s = CompiledSearch(
                    graphs, cycle, ceiling, None, dominance=dominance, back_first=back_first
                )
                assert s.run()
                assert s.best == fewest
                assert s.found is not None
                assert_a_line(g, s.found, cycle)
                compared += 1
    assert compared == 1200


def test_the_beam_finds_only_lines_and_never_fewer_stations_than_the_optimum() -> None:
    """On 300 random instances the beam search from each end, at widths 1 to 64 and with
    each node's loads chosen from its first few or from many (the search's two beams),
    returns a line or nothing; a line it returns has no fewer stations than the exact
    optimum, and at width 64 it finds the optimum on most instances."""
    optimal = tried = 0
    for graphs, cycle, ceiling, fewest in solved_instances(11):
        g = graphs[0]
        for back_first in (False, True):
            for width in (1, 4, 64):
                for scan, _ in salbp.SCANS:
                    s = CompiledSearch(graphs, cycle, ceiling, None, back_first=back_first)
                    masks = s.beam(width, salbp.PER_NODE, 10.0, scan)
                    if masks is not None:
                        assert_a_line(g, masks, cycle)
                        assert fewest <= len(masks) < ceiling
                    if width == 64:
                        tried += 1
                        optimal += masks is not None and len(masks) == fewest
    assert optimal >= 0.9 * tried


def test_a_beam_of_width_one_over_all_loads_is_hoffmann_s_heuristic() -> None:
    """With one node kept and each node's loads all scanned, each station of the beam's
    line holds as much time as the fullest maximal load of the tasks left (the Python
    search's loads, enumerated apart), from the first station or from the last; with
    only each node's first load scanned, some station holds less."""
    emptier = 0
    for graphs, cycle, _, _ in solved_instances(5):
        n = graphs[0].n
        for back_first, g in zip((False, True), graphs, strict=True):
            loads = {}
            for scan in (1, 1 << 20):
                s = CompiledSearch(
                    graphs, cycle, n + 1, None, back_first=back_first, dominance=False
                )
                masks = s.beam(1, 1, 10.0, scan)
                assert masks is not None
                assert_a_line(graphs[0], masks, cycle)
                ref = salbp._Search(g, cycle, n + 1, None)
                order = masks[::-1] if back_first else masks
                # the stations in the order the beam filled them, as tasks of ``g``
                stations = [_in_graph(graphs[0], g, m) for m in order]
                done, fullest = 0, []
                for m in stations:
                    fullest.append(ref._loads(done)[0][1] == sum(g.t[k] for k in _bits(m)))
                    done |= m
                loads[scan] = fullest
            assert all(loads[1 << 20])
            emptier += not all(loads[1])
    assert emptier > 0


def _bits(mask: int) -> Iterator[int]:
    return (k for k in range(mask.bit_length()) if mask >> k & 1)


def _in_graph(forward: LineGraph, g: LineGraph, mask: int) -> int:
    """A station's tasks (a mask over ``forward``'s tasks) as a mask over ``g``'s."""
    index = {task: k for k, task in enumerate(g.original)}
    return sum(1 << index[forward.original[k]] for k in _bits(mask))


def test_a_search_resumed_in_short_slices_ends_where_one_call_ends() -> None:
    """The kernel keeps its whole state between calls: a search stopped and resumed every
    millisecond (Barthol2 at cycle time 99, looking for its published 43 stations) visits
    the nodes of one uninterrupted call and finds its line."""
    inst = _published("Barthol2")
    g = LineGraph(inst, False)

    def search() -> CompiledSearch:
        s = CompiledSearch((g, LineGraph(inst, True)), 99, 44, None)
        s.stop_at = 43
        return s

    whole = search()
    assert whole.run()
    sliced = search()
    calls = 1
    while not sliced.run(time.monotonic() + 0.001):
        calls += 1
    assert calls > 10
    assert whole.found is not None
    assert_a_line(g, whole.found, 99)
    assert (sliced.best, sliced.found, sliced.nodes) == (43, whole.found, whole.nodes)


def test_a_stations_search_resumed_in_short_slices_finds_the_fewest_stations() -> None:
    """The search a SALBP-2 probe keeps between rounds (the Python search, then the
    compiled one and the beam, in turns), stopped and resumed every fifth of a
    millisecond: on 300 random instances, with the Python search first and without, the
    Python search's fewest stations as a line; on Barthol2 at cycle time 99, over many
    calls, a line of its published 43 stations."""
    for graphs, cycle, ceiling, fewest in solved_instances(13):
        g = graphs[0]
        time_of = {task: g.t[k] for k, task in enumerate(g.original)}
        for python_first in (0.0, 0.0002):
            s = salbp._StationsSearch(graphs, cycle, ceiling, 0, python_first)
            while not s.run(time.monotonic() + 0.0002):
                pass
            assert s.found is not None and len(s.found) == s.best == fewest
            assert sorted(task for load in s.found for task in load) == sorted(time_of)
            assert all(sum(time_of[task] for task in load) <= cycle for load in s.found)
    inst = _published("Barthol2")
    s = salbp._StationsSearch((LineGraph(inst, False), LineGraph(inst, True)), 99, 44, 43)
    calls = 1
    while not s.run(time.monotonic() + 0.0002):
        calls += 1
    assert calls > 10
    assert s.found is not None and len(s.found) == 43
    assert all(sum(inst.durations[task] for task in load) <= 99 for load in s.found)


def test_salbp2_probes_cut_short_and_resumed_never_claim_a_wrong_cycle() -> None:
    """Arcus2 with 17 stations (published shortest cycle 8855) in 4 s: probes run out
    of time and later rounds go on with them; the line found is no shorter than the
    optimum, the bound no longer, and a proof only of the optimum."""
    inst = _published("Arcus2")
    durations = inst.durations
    balance = salbp.min_cycle(inst, 17, time.monotonic() + 4.0, workers=1)
    assert len(balance.loads) <= 17
    assert max(sum(durations[k] for k in load) for load in balance.loads) == balance.cycle
    assert balance.lower_cycle <= 8855 <= balance.cycle
    assert not balance.proven or balance.cycle == 8855


@pytest.mark.parametrize("most", [0, 10**6])
def test_a_salbp2_model_larger_than_cpsat_most_leaves_all_the_time_to_the_search(
    most: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Arcus2 with 17 stations in 3 s, the search not done: CP-SAT gets the last quarter
    only where its model is at most ``CPSAT_MOST`` booleans; either way the line is a line
    at its cycle, the bound no longer than the optimum, and a proof only of the optimum."""
    inst = _published("Arcus2")
    started: list[int] = []
    real = salbp._cpsat

    def cpsat(*args: object, **kwargs: object) -> tuple[str, object, int, int]:
        started.append(1)
        return real(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(salbp, "_cpsat", cpsat)
    monkeypatch.setattr(salbp, "CPSAT_MOST", most)
    balance = salbp.min_cycle(inst, 17, time.monotonic() + 3.0, workers=1)
    assert bool(started) == (most > 0)
    assert max(sum(inst.durations[k] for k in load) for load in balance.loads) == balance.cycle
    assert balance.lower_cycle <= 8855 <= balance.cycle
    assert not balance.proven or balance.cycle == 8855


@pytest.mark.parametrize(
    ("graph", "cycle", "stations"),
    [
        ("Barthol2", 97, 44),
        ("Barthol2", 99, 43),
        ("Scholl", 2787, 25),
        ("Arcus2", 11570, 13),
        ("Barthol2", 89, 48),
        ("Scholl", 1787, 39),
    ],
)
def test_published_instances_that_need_the_search_are_proven(
    graph: str, cycle: int, stations: int
) -> None:
    """Instances whose greedy line and bounds leave a gap, solved to the published optimum
    (Scholl's table) and proven; Barthol2 at 97 and 99 are among those SALOME-1 left
    unproven in an hour; Barthol2 at 89 and Scholl at 1787 have so little idle time that
    the depth-first search does not find their lines in a minute, and the beam does."""
    _, doc, _ = read_alb(GRAPHS / f"{graph}.alb")
    doc["line"]["cycle_time"] = cycle
    plan = solve_line(parse_product(doc, graph), 60, workers=1)
    assert plan is not None
    assert (len(plan.stations), plan.optimal) == (stations, True)

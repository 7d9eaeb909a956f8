"""The report's placements against the classic front and issue 23's target check, on
hand-made outcomes whose answers are worked out by hand: 100 queries on 10x10 maps, each
of optimal length 10, so a planner that expands ``e`` cells and returns length ``l``
searches e% of the cells at (l - 10) * 10% path excess."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from wpn_jax import benchmark, distributed, report
from wpn_jax.checkpoint import shipped_weights_dir
from wpn_jax.config import load_config
from wpn_jax.outputs import PlannerOutput

QUERIES = 100


def _outcome(planner, expanded, length, suite="generalized", maps="64x64", solved=QUERIES):
    success = np.arange(QUERIES) < solved
    out = PlannerOutput(
        success=success, length=np.where(success, float(length), np.inf),
        final_cell=np.zeros((QUERIES, 2), int),
        expanded=None if expanded is None else np.full(QUERIES, expanded),
        generated=None, touched=np.full(QUERIES, expanded or 1), expansions=None,
        kernel_reached=None, seconds=0.1)
    return benchmark.Outcome(suite, maps, planner, out, np.full(QUERIES, 10.0),
                             np.zeros((QUERIES, 2), int), np.full(QUERIES, 100), 20.0)


# The front (path excess %, search %): A* (0, 20), WA*-2 (5, 15), GBFS (10, 10).
FRONT = [_outcome("A*", 20, 10.0), _outcome("WA*-2", 15, 10.5), _outcome("GBFS", 10, 11.0)]


def test_placements_against_the_front_worked_out_by_hand():
    outcomes = FRONT + [_outcome("beyond", 5, 10.5), _outcome("dominated", 18, 11.0),
                        _outcome("on", 15, 10.5), _outcome("no search", None, 10.0)]
    placed = {p.planner: p for p in report.placements(outcomes, ["beyond", "dominated", "on",
                                                                 "no search"])}
    assert set(placed) == {"beyond", "dominated", "on"}  # no search: nothing to place
    assert placed["beyond"].front_search == 15.0 and placed["beyond"].gap == -10.0
    assert placed["beyond"].verdict == "beyond the front"
    assert placed["dominated"].front_search == 10.0 and placed["dominated"].gap == 8.0
    assert placed["dominated"].verdict == "dominated by the front"
    assert placed["on"].gap == 0.0 and placed["on"].verdict == "on the front"
    # Flat beyond GBFS: at 30% excess the front still searches GBFS's 10%.
    assert report.front_search_at(np.array([0.0, 5, 10]), np.array([20.0, 15, 10]), 30) == 10


def test_target_check_against_gbfs_and_astar_worked_out_by_hand():
    outcomes = FRONT + [
        _outcome("less search", 5, 10.5),  # 5 - 0.8 * 10 = -3; excess 5 - 10 = -5: met
        _outcome("less excess", 10, 10.4),  # excess 4 - 0.5 * 10 = -1, search 10 - 10 = 0
        _outcome("not enough", 9, 11.0),  # 9 - 8 = +1; excess 10 - 5 = +5: not met
        _outcome("fails more", 5, 10.5, solved=90),  # success 90 - 100 = -10: not met
    ]
    lines = report.target_check(outcomes, ["less search", "less excess", "not enough",
                                           "fails more", "absent"])
    rows = {line.split(" | ")[0].lstrip("| "): line for line in lines[2:]}
    assert set(rows) == {"less search", "less excess", "not enough", "fails more"}
    assert "| -3.00 [-3.00, -3.00] | -5.00 [-5.00, -5.00] |" in rows["less search"]
    assert rows["less search"].endswith("| met |")
    assert "| -1.00 [-1.00, -1.00] | +0.00 [+0.00, +0.00] |" in rows["less excess"]
    assert rows["less excess"].endswith("| met |")
    assert "| +1.00 [+1.00, +1.00] | +0.00 [+0.00, +0.00] |" in rows["not enough"]
    assert rows["not enough"].endswith("| not met |")
    assert "| -10.00 [" in rows["fails more"] and rows["fails more"].endswith("| not met |")


def test_research_section_places_the_directions_and_renames_the_stronger_bag():
    city = [_outcome(name, e, length, suite="large", maps=maps)
            for maps in ("Berlin_0_512", "Paris_0_512")
            for name, e, length in (("A*", 20, 10.0), ("GBFS", 10, 11.0), ("WPN", 12, 11.0))]
    city = [dataclasses.replace(o, group="city") for o in city]
    main = benchmark.Evaluation([], [], [], outcomes=FRONT + [_outcome("WPN", 12, 11.0)] + city)
    research = benchmark.Evaluation(
        [], [], [], missing=[{"planner": "A*-trace-h", "suite": "large",
                              "maps": "Berlin_0_512", "reason": "untrained"}],
        outcomes=[_outcome("A*-trace-h", 5, 10.5)])
    bag = benchmark.Evaluation([], [], [], outcomes=[_outcome("WPN", 16, 10.5)])
    text = "\n".join(report.research_section(main, research, {report.STRONGER_BAG[0]: bag},
                                              ("A*-trace-h",)))
    assert "| A*-trace-h | -3.00 [-3.00, -3.00] | -5.00 [-5.00, -5.00] |" in text
    assert "| generalized 64x64 | A*-trace-h |" in text and "beyond the front" in text
    assert "| generalized 64x64 | WPN (view + map bag) |" in text  # 16 - 15 at 5%: +1
    assert "+1.00 [+1.00, +1.00] | dominated by the front |" in text
    # The large maps pooled per group: WPN's 12% against GBFS's 10% at the same excess.
    assert "| large city (all) | WPN |" in text and "+2.00 [+2.00, +2.00]" in text
    assert "want of weights of that map size: A*-trace-h on Berlin_0_512." in text
    assert report.research_section(main, None, {}, ("A*-trace-h",)) == []



def test_results_md_holds_the_research_section_after_the_latency():
    config = load_config("mixed64")
    config.eval.split = "test"
    config.eval.research_planners = ("A*-trace-h",)
    outcomes = FRONT + [_outcome("WPN", 12, 11.0)]
    main = benchmark.Evaluation([benchmark.outcome_row(o) for o in outcomes], [], [],
                                outcomes=outcomes)
    research = benchmark.Evaluation([], [], [], outcomes=[_outcome("A*-trace-h", 5, 10.5)])
    text = report.markdown(report.Report(config, main, {}, {}, [], research=research),
                           "# Results", [], Path("."))
    latency, beyond = text.index("## One query alone"), text.index("## Beyond the paper")
    assert latency < beyond < text.index("# The experiments")
    assert "| A*-trace-h | -3.00 [-3.00, -3.00] |" in text
    without = report.markdown(report.Report(config, main, {}, {}, []), "# Results", [],
                              Path("."))
    assert "## Beyond the paper" not in without


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="Linux's /proc only")
def test_released_programs_give_back_their_memory_mappings():
    # The report's extra runs release the programs of the runs before: each compiled XLA
    # program holds mappings of its own, and a process has 65,530 by default.
    def mappings():
        return len(Path("/proc/self/maps").read_text().splitlines())

    run = distributed.RunSpec.make(load_config("house64"), ("view",), ("generalized",),
                                   quick=True, weights=shipped_weights_dir() / "house64",
                                   shard_size=250)
    def plan_on(sizes):  # a program per map shape
        plan = distributed.run_planner("view", run)
        for size in sizes:
            plan(np.zeros((2, size, size), bool), np.zeros((2, 2), int),
                 np.full((2, 2), size - 1))

    plan_on([8])  # what the first program costs once (threads, libraries) is paid here
    distributed.release_programs()
    before = mappings()
    plan_on([9, 10])
    grown = mappings() - before
    # About 50 each under the suite's XLA flags (one LLVM module a program): 99 to 104
    # for the two in runs of 2026-12-18, over 100 in every run before that flag.
    assert grown > 40, grown
    distributed.release_programs()
    left = mappings() - before
    assert left < 0.2 * grown, (grown, left)

"""The leaderboard's statistics against an independent implementation, and the report site.

The confidence intervals, IQM and probability of improvement that `valveless leaderboard` and
the results file carry (benchmarks/src/statistics.rs) are recomputed here with SciPy:
`scipy.stats.trim_mean` for the IQM, `scipy.stats.mannwhitneyu` for the probability of
improvement, and `scipy.stats.bootstrap` (unpaired samples, one per scenario: a stratified
bootstrap) for the intervals. The two bootstraps draw different resamples, so the intervals
agree within their Monte Carlo error, not bitwise; the test also checks that an unstratified
bootstrap falls outside that tolerance, so that it would catch the wrong resampling."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

ROOT = Path(__file__).resolve().parents[2]
VALVELESS = ROOT / "target" / "release" / "valveless"
#: The Rust bootstrap's resamples (statistics.rs BOOTSTRAP_RESAMPLES) and SciPy's here.
RESAMPLES = 20_000
#: Agreement of interval ends between the two bootstraps, as a share of the interval's width:
#: with 10 000 and 20 000 resamples a percentile end's Monte Carlo error is about 1% of it.
TOLERANCE = 0.06


def valveless(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([VALVELESS, *map(str, args)], capture_output=True, text=True, check=False)


def short_suite(tmp_path: Path) -> Path:
    suite = tmp_path / "short.toml"
    suite.write_text(
        """schema = "valveless.suite/1"
name = "short"
version = "1.0.0"
description = "two seconds of two scenarios"
[[scenarios]]
name = "hold"
[scenarios.definition]
name = "hold"
description = "hold mid-stroke"
thesis = "—"
preset = "testbed"
control_rate_hz = 50.0
duration_s = 2.0
initial_position_m = 0.25
[scenarios.definition.reference]
kind = "hold"
position_m = 0.3
[[scenarios]]
name = "step"
[scenarios.definition]
name = "step"
description = "a step up"
thesis = "—"
preset = "testbed"
control_rate_hz = 50.0
duration_s = 3.0
initial_position_m = 0.1
[scenarios.definition.reference]
kind = "steps"
initial_m = 0.1
set_points = [{ time_s = 0.5, position_m = 0.3 }]
shaping = { natural_frequency_rad_per_s = 3.0, damping_ratio = 1.0 }
""",
        encoding="utf-8",
    )
    return suite


def bench(tmp_path: Path, controllers: str, seeds: str) -> Path:
    out = tmp_path / "results.json"
    done = valveless("bench", "--quiet", "--suite", short_suite(tmp_path), "--controllers", controllers,
                     "--seeds", seeds, "--json", out)
    assert done.returncode == 0, done.stderr
    return out


#: Synthetic score matrices (controller → scenario → scores over seeds): scenarios far apart in
#: level (so that stratification matters), ties within and across controllers, failed runs (0).
SCENARIOS = ["easy", "mid", "hard", "broken"]


def synthetic_scores() -> dict[str, dict[str, list[float]]]:
    rng = np.random.default_rng(7)
    level = {"easy": 85.0, "mid": 55.0, "hard": 25.0, "broken": 5.0}
    scores: dict[str, dict[str, list[float]]] = {}
    for controller, shift, spread in [("pd+vl", 0.0, 3.0), ("p", -6.0, 4.0), ("policy:a", 2.0, 8.0),
                                      ("policy:b+vl", 1.0, 2.0)]:
        scores[controller] = {
            s: [round(float(np.clip(level[s] + shift + spread * z, 0.0, 100.0)), 1) for z in rng.standard_normal(6)]
            for s in SCENARIOS
        }
    scores["p"]["broken"][:2] = [0.0, 0.0]
    scores["policy:b+vl"]["mid"] = list(scores["pd+vl"]["mid"])  # a tie on every pair of one scenario
    return scores


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory) -> tuple[dict[str, dict[str, list[float]]], list[dict]]:
    """The synthetic scores and the rows `valveless leaderboard --json` ranks them into (the runs
    of a real results file, re-labelled and re-scored)."""
    tmp_path = tmp_path_factory.mktemp("synthetic")
    results = json.loads(bench(tmp_path, "p", "1").read_text(encoding="utf-8"))
    template = results["runs"][0]
    scores = synthetic_scores()
    results["runs"] = [
        {**template, "controller": c, "scenario": s, "seed": seed, "score": score, "failed": score == 0.0,
         "failure": "diverged" if score == 0.0 else None}
        for c, by_scenario in scores.items()
        for s, values in by_scenario.items()
        for seed, score in enumerate(values, start=1)
    ]
    results["presets"] = [[s, "testbed"] for s in SCENARIOS]
    results["seeds"] = list(range(1, 7))
    path = tmp_path / "synthetic.json"
    path.write_text(json.dumps(results), encoding="utf-8")
    done = valveless("leaderboard", path, "--json")
    assert done.returncode == 0, done.stderr
    return scores, json.loads(done.stdout)


def scipy_interval(strata: list[np.ndarray], statistic, seed: int) -> np.ndarray:
    def pooled(*samples, axis=-1):
        return statistic(np.concatenate(samples, axis=axis), axis=axis)

    res = stats.bootstrap(tuple(strata), pooled, n_resamples=RESAMPLES, method="percentile",
                          confidence_level=0.95, vectorized=True, paired=False, rng=seed)
    return np.array([res.confidence_interval.low, res.confidence_interval.high])


def iqm(values, axis=-1):
    return stats.trim_mean(values, 0.25, axis=axis)


def test_score_and_iqm_and_their_stratified_intervals_match_scipy(synthetic):
    scores, rows = synthetic
    assert sorted(row["controller"] for row in rows) == sorted(scores)
    unstratified_misses = 0
    for i, row in enumerate(rows):
        strata = [np.array(scores[row["controller"]][s]) for s in SCENARIOS]
        pooled = np.concatenate(strata)
        assert row["score"] == pytest.approx(pooled.mean(), rel=1e-12)
        assert row["iqm"] == pytest.approx(iqm(pooled), rel=1e-12)
        for key, statistic in [("score_ci95", np.mean), ("iqm_ci95", iqm)]:
            ours = np.array(row[key])
            theirs = scipy_interval(strata, statistic, seed=i)
            width = theirs[1] - theirs[0]
            assert width > 0
            assert np.abs(ours - theirs).max() <= TOLERANCE * width, (row["controller"], key, ours, theirs)
            # Resampling all runs as one sample ignores the strata: a wider interval that this
            # tolerance tells apart.
            flat = scipy_interval([pooled], statistic, seed=i)
            unstratified_misses += np.abs(ours - flat).max() > TOLERANCE * width
    assert unstratified_misses >= len(rows), "the tolerance cannot tell the unstratified bootstrap apart"


def rliable_probability_of_improvement(x: dict[str, list[float]], y: dict[str, list[float]]) -> float:
    """rliable 1.2.0's `probability_of_improvement`: per scenario the Mann-Whitney U of x over y
    divided by the number of pairs, averaged."""
    per_task = []
    for s in SCENARIOS:
        a, b = np.array(x[s]), np.array(y[s])
        per_task.append(stats.mannwhitneyu(a, b, alternative="greater").statistic / (len(a) * len(b)))
    return float(np.mean(per_task))


def test_probability_of_improvement_over_the_best_classical_entry_matches_scipy(synthetic):
    scores, rows = synthetic
    classical = [row for row in rows if "policy:" not in row["controller"]]
    best = max(classical, key=lambda row: row["score"])["controller"]
    assert best == "pd+vl"
    for i, row in enumerate(rows):
        assert row["improvement_baseline"] == best
        if row["controller"] == best:
            assert row["probability_of_improvement"] is None
            assert row["probability_of_improvement_ci95"] is None
            continue
        x, y = scores[row["controller"]], scores[best]
        assert row["probability_of_improvement"] == pytest.approx(rliable_probability_of_improvement(x, y), abs=1e-12)

        def statistic(*samples, axis=-1):
            half = len(samples) // 2
            total = 0.0
            for a, b in zip(samples[:half], samples[half:], strict=True):
                greater = (a[..., :, None] > b[..., None, :]).mean(axis=(-2, -1))
                ties = (a[..., :, None] == b[..., None, :]).mean(axis=(-2, -1))
                total = total + greater + 0.5 * ties
            return total / half

        samples = tuple(np.array(x[s]) for s in SCENARIOS) + tuple(np.array(y[s]) for s in SCENARIOS)
        res = stats.bootstrap(samples, statistic, n_resamples=RESAMPLES, method="percentile", vectorized=True,
                              paired=False, rng=100 + i, batch=2_000)
        theirs = np.array([res.confidence_interval.low, res.confidence_interval.high])
        ours = np.array(row["probability_of_improvement_ci95"])
        width = max(theirs[1] - theirs[0], 1e-9)
        assert np.abs(ours - theirs).max() <= TOLERANCE * width + 1e-12, (row["controller"], ours, theirs)


def test_the_estimates_are_reproducible_and_the_terminal_table_shows_them(synthetic, tmp_path):
    _, rows = synthetic
    again = bench(tmp_path, "p,pd", "3")
    first = json.loads(valveless("leaderboard", again, "--json").stdout)
    second = json.loads(valveless("leaderboard", again, again, "--json").stdout)
    assert first == second, "merging a file with itself changes nothing, intervals included"
    written = json.loads(again.read_text(encoding="utf-8"))
    assert written["schema"] == "valveless.results/2"
    strip = [{k: v for k, v in row.items() if k != "compute_ns_per_update"} for row in written["leaderboard"]]
    assert strip == [{k: v for k, v in row.items() if k != "compute_ns_per_update"} for row in first]
    table = valveless("leaderboard", again).stdout
    assert "score 95% CI" in table and "IQM [95% CI]" in table and "P(> `" in table

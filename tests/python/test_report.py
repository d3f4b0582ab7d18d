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


# --- The report site, in headless Chromium ------------------------------------------------------

#: Debian's Chromium, which scripts/test installs (Playwright cannot download its own build here).
CHROMIUM = Path("/usr/bin/chromium")
#: Where the screenshot of the index goes.
SCREENSHOT = ROOT / "out" / "report-index.png"


def other_suite(tmp_path: Path) -> Path:
    suite = tmp_path / "other.toml"
    suite.write_text(
        short_suite(tmp_path).read_text(encoding="utf-8").replace('name = "short"', 'name = "other"'),
        encoding="utf-8",
    )
    return suite


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> dict:
    """A report of two suites (one of two merged files) with a learned policy, with traces."""
    tmp = tmp_path_factory.mktemp("site")
    files = []
    for name, suite, controllers, seeds in [
        ("short-a.json", short_suite(tmp), "p,pd+vl", "1..2"),
        ("short-b.json", short_suite(tmp), "policy:policies/ppo-vl", "1..2"),
        ("other.json", other_suite(tmp), "p,hybrid", "3"),  # seeds 1…3
    ]:
        out = tmp / name
        done = subprocess.run([VALVELESS, "bench", "--quiet", "--suite", suite, "--controllers", controllers,
                               "--seeds", seeds, "--json", out], capture_output=True, text=True, cwd=ROOT, check=False)
        assert done.returncode == 0, done.stderr
        files.append(out)
    report = tmp / "report"
    done = subprocess.run([VALVELESS, "report", *files, "--out", report, "--traces"], capture_output=True, text=True,
                          cwd=ROOT, check=False)
    assert done.returncode == 0, done.stderr
    assert "0 scoring otherwise than recorded" in done.stdout, done.stdout
    return {"dir": report, "files": files, "tmp": tmp}


@pytest.fixture(scope="module")
def browser():
    sync_api = pytest.importorskip("playwright.sync_api")
    assert CHROMIUM.exists(), f"{CHROMIUM} is missing: scripts/test installs Debian's chromium"
    with sync_api.sync_playwright() as p:
        chromium = p.chromium.launch(executable_path=str(CHROMIUM))
        yield chromium
        chromium.close()


def open_page(browser, url: str):
    """A new page at ``url`` with the problems it reported: console errors, page errors, failed
    requests and any request that is not to a local file."""
    page = browser.new_page()
    problems: list[str] = []
    page.on("console", lambda m: problems.append(f"console {m.type}: {m.text}") if m.type == "error" else None)
    page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
    page.on("requestfailed", lambda r: problems.append(f"failed request: {r.url}"))
    page.on("request", lambda r: None if r.url.startswith("file://") else problems.append(f"network: {r.url}"))
    page.goto(url, wait_until="load")
    return page, problems


def test_every_page_loads_without_errors_and_every_link_and_image_resolves(site, browser):
    root = site["dir"].resolve()
    queue, seen = [root / "index.html"], set()
    csv_links = 0
    while queue:
        path = queue.pop()
        if path in seen:
            continue
        seen.add(path)
        page, problems = open_page(browser, path.as_uri())
        images = page.evaluate(
            """() => Promise.all(Array.from(document.images).map((img) => {
                   img.loading = "eager";
                   return img.decode().then(() => [img.src, img.naturalWidth], () => [img.src, 0]);
               }))"""
        )
        links = page.evaluate("() => Array.from(document.querySelectorAll('a[href]')).map((a) => a.href)")
        page.close()
        assert not problems, (path, problems)
        for src, width in images:
            assert width > 0, f"{path}: image {src} does not load"
        for href in links:
            assert href.startswith("file://"), f"{path}: link {href} leaves the site"
            target = Path(href.removeprefix("file://").split("#")[0])
            assert target.is_file(), f"{path}: link {href} has no target"
            assert root in target.parents or target.parent == root, f"{path}: link {href} leaves the site"
            if target.suffix == ".html":
                queue.append(target)
            csv_links += target.suffix == ".csv"
    # index, 2 boards, 3 + 2 controllers, 2 + 2 scenarios, 3 × 2 × 2 + 2 × 2 × 3 runs
    assert len(seen) == 1 + 2 + 5 + 4 + 24, len(seen)
    assert csv_links == 24, "each run page links its trace once"


def leaderboard_rows(page, board: str) -> list[dict]:
    return page.evaluate(
        """(id) => Array.from(document.querySelectorAll(`#${id} tbody tr`)).map((tr) => ({
               controller: tr.dataset.controller, kind: tr.dataset.kind, shown: !tr.classList.contains("hidden"),
               cells: Array.from(tr.cells).map((td) => td.textContent.trim())}))""",
        f"lb-{board}",
    )


def test_the_leaderboard_lists_every_controller_with_the_json_scores_and_sorts_and_filters(site, browser):
    merged = json.loads(valveless("leaderboard", *site["files"][:2], "--json").stdout)
    page, problems = open_page(browser, (site["dir"] / "index.html").resolve().as_uri())
    rows = leaderboard_rows(page, "short")
    assert [r["controller"] for r in rows] == [r["controller"] for r in merged]
    for shown, row in zip(rows, merged, strict=True):
        cells = shown["cells"]
        assert cells[0].split()[0] == str(row["rank"])
        assert cells[3] == f"{row['score']:.1f}"
        assert cells[4] == f"[{row['score_ci95'][0]:.1f}, {row['score_ci95'][1]:.1f}]"
        assert cells[6] == f"{row['iqm']:.1f}"
        p = row["probability_of_improvement"]
        assert cells[8] == ("–" if p is None else f"{p:.2f}")
        assert shown["kind"] == ("learned" if row["controller"].startswith("policy:") else "classical")
    other = json.loads(site["files"][2].read_text(encoding="utf-8"))["leaderboard"]
    assert [r["controller"] for r in leaderboard_rows(page, "other")] == [r["controller"] for r in other]

    head = page.locator("#lb-short thead th", has_text="score").first
    head.click()
    ascending = [r["controller"] for r in leaderboard_rows(page, "short")]
    assert ascending == [r["controller"] for r in sorted(merged, key=lambda r: r["score"])]
    head.click()
    assert [r["controller"] for r in leaderboard_rows(page, "short")] == ascending[::-1]

    page.locator('#short select[data-filter="lb-short"]').select_option("learned")
    assert [r["controller"] for r in leaderboard_rows(page, "short") if r["shown"]] == ["policy:policies/ppo-vl"]
    page.locator('#short select[data-filter="lb-short"]').select_option("")
    page.locator('#short input[data-filter="lb-short"]').fill("pd")
    assert [r["controller"] for r in leaderboard_rows(page, "short") if r["shown"]] == ["pd+vl"]
    page.locator('#short input[data-filter="lb-short"]').fill("")
    assert all(r["shown"] for r in leaderboard_rows(page, "short"))
    SCREENSHOT.parent.mkdir(exist_ok=True)
    page.screenshot(path=str(SCREENSHOT), full_page=True)
    page.close()
    assert not problems, problems
    assert SCREENSHOT.stat().st_size > 10_000


def test_pages_hold_the_policy_manifest_the_scenario_overlay_and_the_trace_of_show(site, browser):
    board = site["dir"] / "short"
    manifest = json.loads((ROOT / "policies/ppo-vl/manifest.json").read_text(encoding="utf-8"))
    page, _ = open_page(browser, (board / "controllers/policy_policies_ppo-vl.html").resolve().as_uri())
    text = page.inner_text("main")
    assert manifest["algorithm"] in text and str(manifest["training"]["timesteps"]) in text
    assert str(manifest["training"]["seed"]) in text and "composed with" not in text
    page.close()
    page, _ = open_page(browser, (board / "scenarios/step.html").resolve().as_uri())
    assert page.locator("img.plot").count() == 1
    assert page.locator("table.sortable tbody tr").count() == 3, "every controller of the merged files"
    page.close()
    csv = board / "runs/pd_vl/step-seed2.csv"
    show = site["tmp"] / "show.csv"
    done = valveless("show", "--suite", short_suite(site["tmp"]), "--controller", "pd+vl", "--scenario", "step",
                     "--seed", "2", "--csv", show)
    assert done.returncode == 0, done.stderr
    assert csv.read_bytes() == show.read_bytes()


def test_a_report_without_its_suite_says_why_and_an_unrelated_directory_is_kept(site, tmp_path):
    results = json.loads(site["files"][0].read_text(encoding="utf-8"))
    results["suite"]["origin"] = str(tmp_path / "gone.toml")
    orphan = tmp_path / "orphan.json"
    orphan.write_text(json.dumps(results), encoding="utf-8")
    done = valveless("report", orphan, "--out", tmp_path / "report")
    assert done.returncode == 0, done.stderr
    index = (tmp_path / "report/index.html").read_text(encoding="utf-8")
    assert "No plots: the suite cannot be loaded here" in index
    assert not list((tmp_path / "report").rglob("*.svg"))
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("keep me", encoding="utf-8")
    done = valveless("report", orphan, "--out", mine)
    assert done.returncode == 1
    assert "mine" in done.stderr and "holds no report" in done.stderr, done.stderr
    assert (mine / "thesis.tex").read_text(encoding="utf-8") == "keep me"
    assert not (tmp_path / "mine.partial").exists()

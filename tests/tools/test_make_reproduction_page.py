"""tools/make_reproduction_page.py: the Reproduction page's arithmetic, its goals and the file it writes."""

import doctest
import json
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
ITERS = 32


@pytest.fixture(scope="module")
def page(load_tool):
    return load_tool("make_reproduction_page")


def _entry(name, epe, bad2=1.0, iters=None):
    """A summary entry: EPE-high twice the EPE, EPE-low half; bad-1/3 beside bad-2."""
    regions = {
        "all": {"epe": epe, "bad1": bad2 + 5, "bad2": bad2, "bad3": bad2 - 0.5},
        "high": {"epe": 2 * epe, "bad1": 0.0, "bad2": 0.0, "bad3": 0.0},
        "low": {"epe": epe / 2, "bad1": 0.0, "bad2": 0.0, "bad3": 0.0},
    }
    entry = {"name": name, "metrics": {"pooled": regions}}
    if iters is not None:
        entry.update(iters=iters, curve_iters=ITERS)
    return entry


def _curve(epe):
    """A curve constant at ``epe`` (EPE-high twice, EPE-low half), or the given list."""
    values = list(epe) if isinstance(epe, list) else [epe] * ITERS
    return {"pooled": {"epe": values, "epe_high": [2 * v for v in values], "epe_low": [v / 2 for v in values]}}


def _page_results(epe_by_model, *, datasets=("synthetic", "motorcycle"), defaults=True, figures=None, adapted=None):
    """Hand-made ``measure`` results.

    ``epe_by_model``: every model's EPE everywhere (bad-2 1 %, curves constant at it); SGBM EPE 1.5, bad-2
    10 %. ``figures``: ``{dataset: {method: (epe, bad2)}}`` overriding a table's figures (the curves stay).
    ``adapted``: ``{dataset: {model: (epe, bad2, steps)}}``, the adapted copies. ``defaults=False``: a file
    measured before the default iterations (no per-model ``iters``, scored at 32).
    """
    figures = figures or {}
    adapted = adapted or {}
    sgbm = {**_entry("sgbm", 1.5, 10.0), "params": {"num_disparities": 64}, "search_range": "default 64"}
    out = {}
    for key in datasets:
        given = figures.get(key, {})
        iters = 8 if defaults else ITERS
        entries = [_entry("sgbm", *given["sgbm"]) | {"params": sgbm["params"]} if "sgbm" in given else sgbm]
        for n, e in epe_by_model.items():  # a model given by its curve: the table's EPE is the curve's at 8
            entries.append(_entry(n, *given.get(n, (e[7] if isinstance(e, list) else e, 1.0)), iters=iters))
        curves = {n: _curve(e) for n, e in epe_by_model.items()}
        tuned = {}
        for model, (epe, bad2, steps) in adapted.get(key, {}).items():
            name = f"{model}+adapted"
            entries.append(_entry(name, epe, bad2, iters=8))
            curves[name] = _curve(epe)
            label = {"raft_stereo_small": "RAFT-Stereo-small", "wavelet_raft_small": "Wavelet-RAFT-small"}[model]
            tuned[name] = {"model": model, "label": f"{label}, adapted {steps} steps on the test pair", "steps": steps}
            tuned[name]["seconds"] = 240.0
        data = {"frames": 3 if key == "synthetic" else 1, "size": [4, 6], "seconds": 60.0}
        data.update(summary={"methods": entries}, convergence=curves)
        if defaults:
            data["adapted"] = tuned
        out[key] = data
    models = {n: {"parameters": 1e6, "weights": "trained"} for n in epe_by_model}
    if defaults:
        for info in models.values():
            info["iters"] = 8
    return {"iters": ITERS, "models": models, "datasets": out, "machine": {"torch": "2", "threads": 1}}


BOTH = {"raft_stereo_small": 3.0, "wavelet_raft_small": 2.0}
ALL = ("synthetic", "motorcycle", "aloe")
#: Adapted copies on both real pairs at the default steps: Wavelet beats SGBM (EPE 1.5, bad-2 10 %), RAFT does not.
ADAPTED = {key: {"raft_stereo_small": (1.6, 9.0, 100), "wavelet_raft_small": (1.4, 9.0, 100)} for key in ALL[1:]}


def _verdicts(page, results):
    return {(g["dataset"], g["goal"]): g["reached"] for g in page.goals(results)}


def _table(text, title):
    """The rows of the method table under ``### title``, without its header."""
    part = text.split(f"\n### {title}\n", 1)[1].split("\n### ", 1)[0].split("\n## ", 1)[0]
    return [line for line in part.splitlines() if line.startswith("| ") and not line.startswith("| method")]


def test_iterations_to_reach(page):
    assert page.iterations_to_reach([5.0, 3.0, 2.0, 2.0], 2.0) == 3
    assert page.iterations_to_reach([5.0, 3.0], 2.9) is None
    assert page.iterations_to_reach([1.0], 1.0) == 1


def test_the_tables_hold_plain_and_adapted_rows_at_the_default_iterations(page):
    results = _page_results(BOTH, datasets=ALL, adapted=ADAPTED)
    text = page.render_page(results)
    motorcycle = _table(text, "Middlebury 2014 Motorcycle (quarter size): the evaluation pair")
    assert motorcycle == [
        "| SGBM (OpenCV) | – | 1.500 | 15.00 | 10.00 | 9.50 | 3.000 | 0.750 | – |",
        "| RAFT-Stereo-small | 8 | 3.000 | 6.00 | 1.00 | 0.50 | 6.000 | 1.500 | – |",
        "| RAFT-Stereo-small, adapted 100 steps on the test pair | 8 | 1.600 | 14.00 | 9.00 | 8.50 | 3.200 | 0.800 "
        "| **adapted** 100 steps, 4.0 min |",
        "| Wavelet-RAFT-small | 8 | 2.000 | 6.00 | 1.00 | 0.50 | 4.000 | 1.000 | – |",
        "| Wavelet-RAFT-small, adapted 100 steps on the test pair | 8 | 1.400 | 14.00 | 9.00 | 8.50 | 2.800 | 0.700 "
        "| **adapted** 100 steps, 4.0 min |",
    ]
    aloe = _table(text, "Middlebury 2006 Aloe (a third of its size): the validation pair")
    assert [row.split(" | ")[0] for row in aloe] == [
        "| SGBM (OpenCV)",
        "| RAFT-Stereo-small",
        "| RAFT-Stereo-small, adapted 100 steps on the test pair",
        "| Wavelet-RAFT-small",
        "| Wavelet-RAFT-small, adapted 100 steps on the test pair",
    ]
    synthetic = _table(text, "Held-out synthetic test split")
    assert [row.split(" | ")[:2] for row in synthetic] == [
        ["| SGBM (OpenCV)", "–"],
        ["| RAFT-Stereo-small", "8"],
        ["| Wavelet-RAFT-small", "8"],
    ]
    captions = [line for line in text.splitlines() if " frame(s) of 6x4; " in line]
    assert len(captions) == 3, captions
    assert all("; models at their default iterations, 8 (what they were trained with); SGBM" in c for c in captions)
    assert "No adapted rows: a test-time adaptation per scene, 3 of them, would take hours" in captions[0]
    assert "The evaluation pair: no setting (training world, adaptation recipe) is chosen on it." in captions[1]
    assert (
        "The validation pair: settings such as the training world and the adaptation recipe may be chosen"
        in (captions[2])
    )
    assert "No adapted rows" not in captions[1] + captions[2]
    assert "test-time adaptation 16 min in all (4 adaptations)" in text  # 4 x 240 s
    assert "| `wavelet_raft_small` | 1.00 M | 8 | trained |" in text


def test_the_captions_say_when_the_models_differ_in_default_iterations(page):
    results = _page_results(BOTH, datasets=ALL, adapted=ADAPTED)
    for entry in results["datasets"]["motorcycle"]["summary"]["methods"]:
        if entry["name"] == "raft_stereo_small":
            entry["iters"] = 12
    text = page.render_page(results)
    assert "models at their default iterations (RAFT-Stereo-small 12, Wavelet-RAFT-small 8)" in text
    assert "| RAFT-Stereo-small | 12 | 3.000 |" in text


def _goal(page, results, dataset, goal):
    verdicts = _verdicts(page, results)
    assert (dataset, goal) in verdicts, sorted(verdicts)
    return verdicts[(dataset, goal)]


GOAL_A = "Without adaptation, Wavelet-RAFT-small at its default iterations: bad-2 ≤ 20 % and EPE ≤ 2.5 px"


@pytest.mark.parametrize(
    ("epe", "bad2", "reached"),
    [(2.4, 19.9, True), (2.5, 20.0, True), (2.6, 19.0, False), (2.4, 20.1, False)],
)
def test_goal_without_adaptation_on_both_sides_of_its_thresholds(page, epe, bad2, reached):
    results = _page_results(BOTH, datasets=ALL, figures={"motorcycle": {"wavelet_raft_small": (epe, bad2)}})
    assert _goal(page, results, "motorcycle", GOAL_A) is reached
    row = next(g for g in page.goals(results) if g["goal"] == GOAL_A and g["dataset"] == "motorcycle")
    assert row["figures"] == f"at 8 iterations: bad-2 {bad2:.2f} %, EPE {epe:.3f} px"
    assert row["validation"] is False


def _goal_b(label):
    return f"With test-time adaptation (100 steps, the default), {label} better than SGBM (bad-2 and EPE)"


@pytest.mark.parametrize(
    ("epe", "bad2", "reached"),
    [(1.4, 9.0, True), (1.6, 9.0, False), (1.4, 10.0, False), (1.4, 10.5, False), (1.5, 9.0, False)],
)
def test_goal_with_adaptation_on_both_sides_of_sgbm(page, epe, bad2, reached):
    adapted = {"motorcycle": {"raft_stereo_small": (epe, bad2, 100), "wavelet_raft_small": (1.0, 5.0, 100)}}
    results = _page_results(BOTH, datasets=ALL, adapted=adapted)  # SGBM: EPE 1.5, bad-2 10 %
    assert _goal(page, results, "motorcycle", _goal_b("RAFT-Stereo-small")) is reached
    assert _goal(page, results, "motorcycle", _goal_b("Wavelet-RAFT-small")) is True
    # the plain models (EPE 3.0 / 2.0, bad-2 1 %) are not better than SGBM: EPE above 1.5
    plain = "Wavelet-RAFT-small better than SGBM without adaptation (bad-2 and EPE)"
    assert _goal(page, results, "motorcycle", plain) is False
    assert _goal(page, results, "aloe", _goal_b("RAFT-Stereo-small")) is None  # not adapted on Aloe here


def test_goal_with_adaptation_is_not_measured_without_adapted_rows_or_at_other_steps(page):
    plain = _page_results(BOTH, datasets=ALL)
    assert _goal(page, plain, "motorcycle", _goal_b("Wavelet-RAFT-small")) is None
    row = next(g for g in page.goals(plain) if g["goal"] == _goal_b("Wavelet-RAFT-small"))
    assert row["figures"] == "not measured (measure --adapt)"
    other = _page_results(BOTH, datasets=ALL, adapted={"motorcycle": {"wavelet_raft_small": (1.0, 5.0, 50)}})
    row = next(
        g for g in page.goals(other) if g["goal"] == _goal_b("Wavelet-RAFT-small") and g["dataset"] == "motorcycle"
    )
    assert row["reached"] is None
    assert row["figures"].startswith("adapted 50 steps, not the default 100: bad-2 5.00 % vs 10.00 %")
    text = page.render_page(plain)
    assert f"| motorcycle | {_goal_b('Wavelet-RAFT-small')} | not measured (measure --adapt) | not measured |" in text


def test_goal_plain_models_against_sgbm_on_both_sides(page):
    goal = "RAFT-Stereo-small better than SGBM without adaptation (bad-2 and EPE)"
    better = _page_results(BOTH, figures={"motorcycle": {"raft_stereo_small": (1.4, 9.9)}})
    assert _goal(page, better, "motorcycle", goal) is True
    worse = _page_results(BOTH, figures={"motorcycle": {"raft_stereo_small": (1.4, 10.1)}})
    assert _goal(page, worse, "motorcycle", goal) is False
    assert _goal(page, _page_results(BOTH), "motorcycle", goal) is False  # EPE 3.0 against SGBM's 1.5


def test_goals_from_the_curves_on_both_sides(page):
    high = "Wavelet-RAFT-small lower EPE-high than RAFT-Stereo-small at equal iterations"
    at8 = "Wavelet-RAFT-small at 8 iterations no worse than RAFT-Stereo-small at 32 (EPE)"
    results = _page_results(BOTH, datasets=ALL)
    for dataset in ALL:
        assert _goal(page, results, dataset, high) is True
        assert _goal(page, results, dataset, at8) is True
    # Wavelet lower but at one iteration: not at every iteration; 3.0 at 8 against RAFT's 3.0 at 32: no worse
    crossing = _page_results({**BOTH, "wavelet_raft_small": [2.0] * 7 + [3.0] + [2.0] * 24}, datasets=ALL)
    assert _goal(page, crossing, "synthetic", high) is False
    assert _goal(page, crossing, "synthetic", at8) is True
    row = next(g for g in page.goals(crossing) if g["goal"] == high and g["dataset"] == "synthetic")
    assert row["figures"] == "lower at 31 of 32 iterations; at 32: 4.000 vs 6.000"
    late = _page_results({**BOTH, "wavelet_raft_small": [2.0] * 7 + [3.1] + [2.0] * 24}, datasets=ALL)
    assert _goal(page, late, "motorcycle", at8) is False


def test_the_validation_pairs_goals_are_information_in_the_details(page):
    results = _page_results(BOTH, datasets=ALL, adapted=ADAPTED)
    rows = page.goals(results)
    assert {g["dataset"] for g in rows if g["validation"]} == {"aloe"}
    assert all(g["validation"] == (g["dataset"] == "aloe") for g in rows)
    text = page.render_page(results)
    top, details = text.split("\n## Details\n")
    assert "| aloe (validation pair) |" not in top
    assert "\n### Goals on the validation pair\n" in details
    assert f"| aloe (validation pair) | {GOAL_A} | at 8 iterations: bad-2 1.00 %, EPE 2.000 px | yes |" in details
    counted = [g for g in rows if not g["validation"]]
    reached = sum(g["reached"] is True for g in counted)
    assert f"- Goals reached: {reached} of {len(counted)}. Not reached: " in top
    aloe = [g for g in rows if g["validation"]]
    assert (
        f"- On the validation pair (Aloe) the same goals: {sum(g['reached'] is True for g in aloe)} of {len(aloe)}"
        in top
    )


def test_the_goals_table_lists_the_goals_it_computes(page):
    results = _page_results(BOTH, datasets=ALL, adapted=ADAPTED)
    results["goals"] = [{"dataset": "x", "goal": "stale", "figures": "", "reached": True}]  # an old results file's
    text = page.render_page(results)
    assert "| x | stale |" not in text
    assert (
        f"| motorcycle | {_goal_b('Wavelet-RAFT-small')} | bad-2 9.00 % vs 10.00 %, EPE 1.400 vs 1.500 | yes |" in text
    )
    assert (
        f"| motorcycle | {_goal_b('RAFT-Stereo-small')} | bad-2 9.00 % vs 10.00 %, EPE 1.600 vs 1.500 | **no** |"
        in text
    )
    assert f"| motorcycle | {GOAL_A} | at 8 iterations: bad-2 1.00 %, EPE 2.000 px | yes |" in text


def test_results_measured_before_the_default_iterations_still_render(page):
    old = _page_results(BOTH, defaults=False)  # no per-model iters, no adapted methods, no Aloe
    text = page.render_page(old)
    assert "models at 32 iterations (measured before the tables moved to each model's default iterations" in text
    assert "### Middlebury 2006 Aloe" not in text
    assert "| RAFT-Stereo-small | 32 | 3.000 |" in text
    assert _goal(page, old, "motorcycle", GOAL_A) is None
    assert _goal(page, old, "motorcycle", _goal_b("RAFT-Stereo-small")) is None
    assert "(not its default iterations: re-measure) | not measured |" in text
    assert "No adapted rows (measured without `--adapt`)." in text
    assert "- Wavelet-RAFT-small against RAFT-Stereo-small at 32 iterations, EPE: 2.000 vs 3.000 (synthetic)" in text
    assert "| `raft_stereo_small` | 1.00 M | – | trained |" in text


def test_page_with_the_ablation_has_its_column_and_section(page):
    text = page.render_page(_page_results({**BOTH, "wavelet_raft_small_gru": 2.5}))
    assert "| iterations | RAFT-Stereo-small EPE / high / low | Wavelet-RAFT-small EPE / high / low " in text
    assert "| Wavelet-RAFT-small w/o HPU EPE / high / low |" in text
    assert "\n### The `w/o HPU` ablation\n" in text
    assert "was not trained" not in text
    assert "| Wavelet-RAFT-small w/o HPU | 8 | 2.500 |" in text
    # full 2.0 < w/o HPU 2.5 < baseline 3.0: the paper's order, at 8 iterations on both data sets
    assert "| synthetic | 8 | 3.000 / 6.000 | 2.500 / 5.000 | 2.000 / 4.000 | yes | yes |" in text
    assert "motorcycle: lower EPE at 32 and lower EPE-high at 32 of 32 iterations" in text
    assert "`wavelet_raft_small_gru` (shipped weights: trained)" in text
    assert "`w/o HPU` ablation (RAFT-Stereo's GRU fed with F_h in place of the HPU), trained identically" in text
    worse = page.render_page(_page_results({**BOTH, "wavelet_raft_small_gru": 1.0}))
    assert "| motorcycle | 8 | 3.000 / 6.000 | 1.000 / 2.000 | 2.000 / 4.000 | **no** | **no** |" in worse
    without = page.render_page(_page_results(BOTH))
    assert "was not trained" in without
    assert "w/o HPU EPE" not in without
    from_run = _page_results({**BOTH, "wavelet_raft_small_gru": 2.5})
    from_run["models"]["wavelet_raft_small_gru"]["checkpoint"] = "runs/gru/checkpoints/step_00001200/model.safetensors"
    assert "weights trained, from the checkpoint `model.safetensors`" in page.render_page(from_run)


def test_the_paper_figures_are_on_the_page(page):
    results = _page_results(BOTH, figures={"synthetic": {"raft_stereo_small": (9.0, 1.0)}})  # the table, not the curve
    text = page.render_page(results)
    row = next(line for line in text.splitlines() if line.startswith("| EPE-high, 32 iterations |"))
    assert (
        row
        == f"| EPE-high, 32 iterations | {page.PAPER_SCENEFLOW['RAFT-Stereo']['epe_high']} | 26.48 | 6.000 | 4.000 |"
    )
    assert "| EPE, 32 iterations | 0.53 | 0.46 | 3.000 | 2.000 |" in text  # read off the curves at 32
    ablation = page.render_page(_page_results({**BOTH, "wavelet_raft_small_gru": 2.5}))
    assert "EPE 0.62 (RAFT-Stereo) → 0.58 (w/o HPU) → 0.52 px (Wavelet-RAFT)" in ablation


def test_ablation_rows_check_the_paper_order(page):
    results = _page_results({**BOTH, "g": 3.5})
    rows = page.ablation_rows(results, "g", [8])
    assert [(r["dataset"], r["hpu_better"], r["paper_order"]) for r in rows] == [
        ("synthetic", True, False),  # the ablation is worse than the baseline: not the paper's order
        ("motorcycle", True, False),
    ]


def test_the_committed_page_says_how_this_script_makes_it(page):
    committed = (REPO / "docs" / "reproduction.md").read_text()
    text = page.render_page(_page_results(BOTH))
    assert page.GENERATED in committed
    assert page.GENERATED in text
    regenerate = "```bash\n" + "\n".join(page.REGENERATE) + "\n```"
    assert regenerate in committed
    assert regenerate in text
    assert "measure --adapt" in page.REGENERATE[0]  # the page's adapted rows come from --adapt


def test_main_writes_the_page_and_copies_the_plots(page, tmp_path, capsys):
    runs, docs = tmp_path / "repro", tmp_path / "docs"
    runs.mkdir()
    docs.mkdir()
    results = _page_results(BOTH, datasets=ALL, adapted={"motorcycle": ADAPTED["motorcycle"]})
    (runs / "results.json").write_text(json.dumps(results))
    (runs / "convergence_synthetic.png").write_bytes(b"png bytes")
    (runs / "convergence_aloe.png").write_bytes(b"aloe png")
    assert page.main([str(runs / "results.json"), "--docs", str(docs)]) == 0
    out = capsys.readouterr().out
    assert "NOT reached: motorcycle: RAFT-Stereo-small better than SGBM without adaptation" in out
    assert f"reached: motorcycle: {_goal_b('Wavelet-RAFT-small')}" in out
    assert f"not measured: aloe (validation pair): {_goal_b('Wavelet-RAFT-small')}" in out
    assert f"wrote {docs / 'reproduction.md'}" in out
    assert (docs / "reproduction.md").read_text() == page.render_page(results)
    assert (docs / "img" / "reproduction_convergence_synthetic.png").read_bytes() == b"png bytes"
    assert (docs / "img" / "reproduction_convergence_aloe.png").read_bytes() == b"aloe png"
    assert not (docs / "img" / "reproduction_convergence_motorcycle.png").exists()  # no plot: none copied
    assert sorted(p.name for p in docs.rglob("*")) == [
        "img",
        "reproduction.md",
        "reproduction_convergence_aloe.png",
        "reproduction_convergence_synthetic.png",
    ]


def test_main_refuses_what_the_page_cannot_be_made_from(page, tmp_path, capsys):
    docs = tmp_path / "docs"
    docs.mkdir()
    missing = tmp_path / "nope.json"
    assert page.main([str(missing), "--docs", str(docs)]) == 2
    assert f"error: {missing}: no such results file" in capsys.readouterr().err
    broken = tmp_path / "broken.json"
    broken.write_text("{")
    assert page.main([str(broken), "--docs", str(docs)]) == 2
    assert f"error: {broken}: expected the JSON that measure writes" in capsys.readouterr().err
    one = tmp_path / "one.json"
    one.write_text(json.dumps(_page_results({"raft_stereo_small": 3.0})))
    assert page.main([str(one), "--docs", str(docs)]) == 2
    err = capsys.readouterr().err
    assert "the page needs both models, the synthetic split and Motorcycle; missing wavelet_raft_small" in err
    aloe_only = tmp_path / "aloe.json"
    aloe_only.write_text(json.dumps(_page_results(BOTH, datasets=("aloe",))))
    assert page.main([str(aloe_only), "--docs", str(docs)]) == 2
    assert "missing synthetic, motorcycle (measure them" in capsys.readouterr().err
    full = tmp_path / "full.json"
    full.write_text(json.dumps(_page_results(BOTH)))
    assert page.main([str(full), "--docs", str(tmp_path / "no-docs")]) == 2
    assert f"error: {tmp_path / 'no-docs'}: expected the docs folder" in capsys.readouterr().err
    assert list(docs.iterdir()) == []


def test_doctests(page):
    result = doctest.testmod(page)
    assert result.attempted > 0
    assert result.failed == 0, result


def test_the_page_top_is_the_summary_and_the_rest_is_details(page):
    results = _page_results({**BOTH, "wavelet_raft_small_gru": 2.5}, datasets=ALL, adapted=ADAPTED)
    text = page.render_page(results)
    headings = [line for line in text.splitlines() if line.startswith("## ")]
    assert headings == ["## The models against SGBM", "## Goals", "## Reading", "## Details"]
    top, details = text.split("\n## Details\n")
    machine = (
        "**The machine.** Measured with torch 2 on 1 CPU thread(s); synthetic split 1 min, Motorcycle 60 s, Aloe 60 s"
    )
    assert machine in top
    assert "### Held-out synthetic test split" in top
    assert "### Middlebury 2014 Motorcycle (quarter size): the evaluation pair" in top
    assert "### Middlebury 2006 Aloe (a third of its size): the validation pair" in top
    assert "| SGBM (OpenCV) | – | 1.500 |" in top
    assert (
        "- Lowest EPE: synthetic: SGBM (OpenCV) (1.500); motorcycle: Wavelet-RAFT-small, adapted 100 steps on the "
        "test pair (1.400); aloe (validation pair): Wavelet-RAFT-small, adapted 100 steps on the test pair (1.400)."
    ) in top
    assert (
        "- Wavelet-RAFT-small against RAFT-Stereo-small at their default iterations (8), EPE: 2.000 vs 3.000 "
        "(synthetic)"
    ) in top
    assert (
        "- Test-time adaptation (100 steps on the pair itself), EPE / bad-2 before → after: motorcycle: "
        "RAFT-Stereo-small 3.000 → 1.600 px / 1.0 → 9.0 %, Wavelet-RAFT-small 2.000 → 1.400 px / 1.0 → 9.0 %; "
        "aloe (validation pair): "
    ) in top
    assert len(top.splitlines()) <= 100, len(top.splitlines())
    for part in (
        "EPE against iterations",
        "| paper RAFT-Stereo |",
        "### The `w/o HPU` ablation",
        "### Goals on the validation pair",
        "### Regenerate",
    ):
        assert part not in top and part in details, part
    on_a_cpu = _page_results(BOTH)
    on_a_cpu["machine"]["cpu"] = "x86_64"
    assert "**The machine.** Measured on x86_64 with torch 2" in page.render_page(on_a_cpu)

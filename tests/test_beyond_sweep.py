"""The learners beyond the paper in the sweep and the report (issue 19): experiment=beyond's
systems validate and expand into the right RunSpecs; a small beyond sweep through the real
Ray and the real MLflow ends with the beyond report (its table, figures and artifacts, and no
paper claims); experiment=scale expands over the maze sizes, naive runs its own steps, and its
report draws ns/step against |S| from a tiny run."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from conftest import Store

from jobs import sweep as sweep_mod
from jobs import table1 as table1_entry
from jobs import vocab
from jobs.errors import UserError
from jobs.report import figure2, scale
from jobs.report.figure2 import Counts
from jobs.run.config import compose_config, load_sweep, resolve

BEYOND_SYSTEMS = {"Q-learning": ("q", 0.0, 0.0), "PW Q(0.95)": ("pw", 0.95, 0.3),
                  "Fast Q(0.95)": ("fast", 0.95, 0.3),
                  "Fast Watkins Q(0.95)": ("watkins", 0.95, 0.3),
                  "Fast Sarsa(0.95)": ("sarsa", 0.95, 0.4),
                  "True online Sarsa(0.95)": ("true_online_sarsa", 0.95, 0.0)}
# a few seconds: 5 mazes (the fewest an interval is computed on) of 10x10, 4,000 steps
TINY = ["maze.size=10", "maze.count=5", "run.steps=4000", "run.monitor_every=500",
        "run.final_window=500", "tracking.curve_every=null"]


# --- the presets' grids ----------------------------------------------------------------------


def test_beyond_preset_is_the_six_systems_on_the_paper_mazes():
    sweep = load_sweep(["experiment=beyond"])
    assert sweep.preset == "beyond" and sweep.report == "beyond"
    assert len(sweep.specs) == 6 * 20
    systems = {s.system: (s.algorithm, s.lam, s.beta) for s in sweep.specs}
    assert systems == BEYOND_SYSTEMS
    assert {s.maze_index for s in sweep.specs} == set(range(20))
    assert {(s.maze_size, s.steps, s.gamma) for s in sweep.specs} == {(100, 5_000_000, 0.99)}
    for spec in sweep.specs:
        if spec.algorithm in ("watkins", "sarsa", "true_online_sarsa"):
            # the lazy machinery's options, from conf/systems/table1.yaml's shared ones
            assert {name for name, _ in spec.options} == {"rescale_threshold", "trace_floor"}
            assert spec.trace == "accumulating"


def test_beyond_runs_share_their_keys_with_table1_where_the_system_is_the_same():
    """Q-learning, Fast Q(0.95) and PW Q(0.95) are Table 1's runs: a store that has Table 1
    reuses them."""
    table1 = {s.key for s in load_sweep(["experiment=table1"]).specs}
    beyond = {s.system: s.key in table1 for s in load_sweep(["experiment=beyond"]).specs}
    assert beyond == {name: name in ("Q-learning", "PW Q(0.95)", "Fast Q(0.95)")
                      for name in BEYOND_SYSTEMS}


def test_true_online_sarsa_refuses_a_decaying_learning_rate():
    with pytest.raises(UserError, match="beta"):
        load_sweep(["experiment=beyond",
                    "systems.extra=[{algorithm:true_online_sarsa,lam:0.95,beta:0.3}]"])


def test_report_must_name_a_report():
    with pytest.raises(UserError, match="report: expected true, false or one of"):
        load_sweep(["experiment=smoke", "report=bogus"])


def test_scale_preset_spans_ten_to_a_million_states():
    config = resolve(compose_config(["experiment=scale"]))
    assert config["maze"]["size"] == [10, 32, 100, 316, 1000]
    assert config["report"] == "scale" and config["maze"]["count"] == 1
    # expanded at small sizes (generating the 1000 x 1000 maze to validate it takes 10 s)
    sweep = load_sweep(["experiment=scale", "maze.size=[10,32]"])
    assert len(sweep.specs) == 2 * 14 * 3  # sizes x systems x seeds
    by_size = {}
    for spec in sweep.specs:
        by_size.setdefault(spec.maze_size, set()).add(spec.system)
        if spec.algorithm == "naive":  # its own steps, the block and window clipped to them
            assert (spec.steps, spec.monitor_every, spec.final_window) == (2000, 2000, 2000)
        else:
            assert spec.steps == 2_000_000 and spec.monitor_every == 10_000
    assert set(by_size) == {10, 32}
    assert {s for s in by_size[10] if "(0.95)" in s} == {
        "Fast Q(0.95)", "Fast Watkins Q(0.95)", "PW Q(0.95)", "Naive Q(0.95)"}
    assert "Q-learning" in by_size[32] and "PW Q(0.99)" in by_size[32]


@pytest.mark.parametrize("override, message", [
    ("run.steps_by_learner={nope:5}", "run.steps_by_learner.nope: not a learner"),
    ("run.steps_by_learner={naive:0}", "run.steps_by_learner.naive: must be >= 1"),
    ("run.steps_by_learner=5", "run.steps_by_learner: expected a mapping"),
    ("maze.size=[10,2]", r"maze.size\[1\]: must be >= 4"),
    ("maze.size=[]", "the grid is empty: maze.size"),
])
def test_scale_inputs_are_checked(override, message):
    with pytest.raises(UserError, match=message):
        load_sweep(["experiment=smoke", override])


# --- the beyond sweep end to end -------------------------------------------------------------


@pytest.fixture(scope="module")
def beyond(tmp_path_factory, ray_local):
    store = Store(tmp_path_factory.mktemp("beyond") / "qlambda-runs")
    assert sweep_mod.main(["experiment=beyond", *TINY, *store.overrides]) == 0
    client = store.client()
    exp = client.get_experiment_by_name(vocab.DEFAULT_EXPERIMENT)
    parent, = client.search_runs([exp.experiment_id],
                                 f"tags.`{vocab.TAG_ROLE}` = '{vocab.ROLE_SWEEP}'")
    return store, parent.info.run_id


def test_the_beyond_sweep_ends_with_its_report(beyond):
    store, parent = beyond
    out = store.dir / "reports" / parent
    for name in ("report.html", "beyond.md", "beyond.csv", "beyond.tex", "beyond.json",
                 "readme.md", "beyond_curves.png", "beyond_cpu.png", "fig2_beyond.png"):
        assert (out / name).is_file(), name
    assert not (out / "table1.md").exists() and not (out / "claims.md").exists()
    rows = list(csv.DictReader(line for line in (out / "beyond.csv").read_text().splitlines()
                               if not line.startswith("#")))
    assert {r["system"]: (r["algorithm"], float(r["lambda"]), float(r["beta"]))
            for r in rows} == BEYOND_SYSTEMS
    for r in rows:  # 5 mazes: every cell has its bootstrap interval
        assert int(r["n_runs"]) == 5 and int(r["n_mazes"]) == 5
        for metric in ("final", "total", "cpu"):
            assert float(r[f"{metric}_low"]) <= float(r[f"{metric}_mean"]) \
                <= float(r[f"{metric}_high"]), (r["system"], metric)
        # CPU/Q on every row; the paper's cells only on its own rows (same system and beta)
        assert r["cpu_ratio_q"] != ""
        assert (r["paper_final_mean"] != "") == (r["algorithm"] in ("q", "fast", "pw"))
    page = (out / "report.html").read_text()
    assert "True online Sarsa(0.95)" in page and "data:image/png;base64," in page
    assert "class=\"verdict" not in page and "claims are not tested" in page
    assert json.loads((out / "beyond.json").read_text())["report"] == "beyond"


def test_the_beyond_report_is_logged_to_the_parent_without_claims(beyond):
    store, parent = beyond
    client = store.client()
    logged = {f.path for f in client.list_artifacts(parent, vocab.A_REPORT_DIR)}
    for name in ("report.html", "beyond.md", "fig2_beyond.png", "beyond_curves.png"):
        assert f"{vocab.A_REPORT_DIR}/{name}" in logged
    assert vocab.A_TABLE in logged
    tags = client.get_run(parent).data.tags
    assert vocab.TAG_CLAIMS not in tags and not any(t.startswith(vocab.TAG_CLAIM) for t in tags)


def test_jobs_table1_rebuilds_the_beyond_report(beyond, tmp_path, capsys):
    store, parent = beyond
    assert table1_entry.main(["--parent-run", parent, "--tracking-uri", store.uri,
                              "--out", str(tmp_path), "--no-log", "--strict"]) == 0
    assert (tmp_path / "beyond.md").is_file() and (tmp_path / "fig2_beyond.png").is_file()
    shown = capsys.readouterr().out
    assert "Fast Watkins Q(0.95)" in shown and "claim 1" not in shown


def test_the_beyond_panel_counts_the_new_learners():
    counts = figure2.worst_case_beyond(lambdas=(0.9,), steps=300)
    assert [c.algorithm for c in counts] == list(figure2.BEYOND)
    for c in counts:
        if c.algorithm != "fast":  # lazy: no sweeps, at most 2|A| + 2 a step
            assert c.per_step.max() <= 2 * figure2.N_ACTIONS + 2, c.algorithm


# --- the scale sweep end to end --------------------------------------------------------------


def test_a_tiny_scale_sweep_draws_ns_per_step_against_states(tmp_path, ray_local):
    store = Store(tmp_path / "qlambda-runs")
    assert sweep_mod.main([
        "experiment=scale", "maze.size=[6,12]", "run.steps=3000", "run.monitor_every=1000",
        "run.final_window=1000", "run.steps_by_learner={naive:500}",
        "systems.lambdas=[0.9,0.95]", "systems.betas=[0.2,0.3]", "seeds=[0]",
        *store.overrides]) == 0
    reports = list((store.dir / "reports").iterdir())
    assert len(reports) == 1
    out = reports[0]
    for name in ("report.html", "scale.md", "scale.csv", "scale.json", "scale.png"):
        assert (out / name).is_file(), name
    rows = list(csv.DictReader((out / "scale.csv").read_text().splitlines()))
    assert len(rows) == 2 * (1 + 3 * 2 + 1)
    assert {int(r["states"]) for r in rows} == {36, 144}
    for r in rows:
        assert float(r["ns_per_step"]) == pytest.approx(
            float(r["cpu_time_s"]) / int(r["steps"]) * 1e9, rel=1e-5)
        assert int(r["steps"]) == (500 if r["algorithm"] == "naive" else 3000)
    found = json.loads((out / "scale.json").read_text())["findings"]
    assert any(f["finding"].startswith("Fast Q(0.95)") and "target" in f for f in found)
    assert any(f["finding"].startswith("PW Q(λ) at |S| = 144") for f in found)


def test_scale_findings_say_what_was_measured():
    def timing(system, algorithm, lam, size, ns):
        return scale.Timing(system, algorithm, lam, size, size * size, 1000, ns * 1e-6, "r")

    runs = [timing("Fast Q(0.95)", "fast", 0.95, 10, 30), timing("Fast Q(0.95)", "fast", 0.95,
                                                                 1000, 75),
            timing("Naive Q(0.95)", "naive", 0.95, 10, 100),
            timing("Naive Q(0.95)", "naive", 0.95, 1000, 1e6),
            timing("PW Q(0.7)", "pw", 0.7, 10, 80), timing("PW Q(0.99)", "pw", 0.99, 10, 400)]
    found = {f["finding"].split(":")[0]: f for f in scale.findings(runs)}
    assert found["Fast Q(0.95)"]["value"] == pytest.approx(2.5)
    assert found["Fast Q(0.95)"]["met"] is False
    assert found["Naive Q(0.95)"]["slope"] == pytest.approx(1.0)
    assert found["PW Q(λ) at |S| = 100"]["grows_with_lambda"] is True
    assert scale.figure(runs)[:8] == b"\x89PNG\r\n\x1a\n"


def test_fake_counts_without_the_new_learners_still_draw_their_panel(tmp_path):
    """A caller's Figure 2 counts (Table 1's learners only) do not replace the beyond panel's."""
    from jobs.report import beyond as beyond_report

    counts = [Counts(a, lam, np.full(50, 12)) for a in ("pw", "fast") for lam in (0.7, 0.99)]
    assert beyond_report.draw_figures([], [], counts)["fig2_beyond"][:4] == b"\x89PNG"

"""Figure 2 from the real learners: worst-case Q-value updates per step (every SAP once).

The paper: PW's count rises by one per step toward log ε / log γλ (the lifetime of a trace
above ε) and stays there; Fast Q(λ) costs about 2|A| + 3 per step on average, with
occasional sweep spikes.
"""

from __future__ import annotations

import io
import math

import numpy as np
import pytest
from matplotlib import image

from jobs.report import figure2, figures


@pytest.fixture(scope="module")
def counts():
    return {(c.algorithm, c.lam): c for c in figure2.worst_case()}


@pytest.mark.parametrize("lam", figure2.LAMBDAS)
def test_pw_rises_by_one_per_step_to_log_eps_over_log_gamma_lambda(counts, lam):
    per_step = counts[("pw", lam)].per_step
    limit = figure2.pw_plateau(lam)  # log ε / log γλ
    rising = int(math.floor(limit))
    assert np.array_equal(per_step[:rising], np.arange(1, rising + 1)), (
        f"PW Q({lam}) should touch |H| + 1 = t SAPs at step t while no trace has expired: "
        f"{per_step[:10]}...")
    plateau = per_step[-1] - 1  # |H| once traces expire
    assert abs(plateau - limit) <= 1, (
        f"PW Q({lam}): |H| settles at {plateau}, the paper's log ε / log γλ = {limit:.1f}")
    assert np.all(per_step[rising + 2:] == per_step[-1]), f"PW Q({lam}) does not stay flat"


@pytest.mark.parametrize("lam", figure2.LAMBDAS)
def test_fast_costs_about_2a_plus_3_on_average(counts, lam):
    c = counts[("fast", lam)]
    base = 2 * figure2.N_ACTIONS + 2  # |A| for s_t, |A| for V(s_{t+1}), the SAP and line 7
    assert np.count_nonzero(c.per_step == base) > 0.95 * c.per_step.size, (
        f"Fast Q({lam}): a step without a sweep should cost {base}: "
        f"{np.unique(c.per_step, return_counts=True)}")
    assert c.per_step.min() == base
    assert abs(c.mean - figure2.fast_average()) <= 1.5, (
        f"Fast Q({lam}) averages {c.mean:.2f} updates/step, the paper's 2|A| + 3 = "
        f"{figure2.fast_average()}")
    sweeps = c.mean - base
    assert 0.5 <= sweeps <= 2.5, f"Fast Q({lam}): sweeps cost {sweeps:.2f} per step, ~2 expected"


def test_fast_sweeps_spike_and_pw_costs_far_more_at_high_lambda(counts):
    for lam in (0.7, 0.9):
        assert counts[("fast", lam)].per_step.max() > figure2.pw_plateau(lam), (
            f"Fast Q({lam}) should show sweep spikes over the {figure2.STEPS} steps")
    pw, fast = counts[("pw", 0.99)], counts[("fast", 0.99)]
    assert pw.per_step[-1] > 40 * fast.mean, "PW Q(0.99) should cost ~50× Fast Q(0.99)"


def test_fast_cost_follows_the_number_of_actions():
    c = figure2.count_updates("fast", 0.9, steps=300, n_actions=3)
    assert np.median(c.per_step) == 2 * 3 + 2, np.unique(c.per_step)


def test_figure_2_is_a_picture(counts):
    png = figures.figure_2(list(counts.values()))
    pixels = image.imread(io.BytesIO(png), format="png")
    assert pixels.shape[0] > 500 and pixels.shape[1] > 600, pixels.shape
    assert pixels[..., :3].std() > 0.05, "Figure 2 is blank"


def test_figure_2_is_made_once_per_version_of_the_code(counts, tmp_path, monkeypatch):
    monkeypatch.setattr(figure2, "CACHE_DIR", tmp_path)
    made = figures.figure_2_of_this_code()
    assert made == figures.figure_2(list(counts.values())), "the real learners' Figure 2"
    assert len(list(tmp_path.glob("figure2-*.png"))) == 1, "kept for the next report"

    def no_recount(*args, **kwargs):
        raise AssertionError("Figure 2 was counted again for the same code")

    monkeypatch.setattr(figure2, "worst_case", no_recount)
    assert figures.figure_2_of_this_code() == made
    assert figure2.code_key("drawing v1") != figure2.code_key("drawing v2"), \
        "another version of the code makes another Figure 2"

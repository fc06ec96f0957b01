"""Fig 50 analogue (issue 11 item 8): the rule in use and every selectable rule."""

import numpy as np

from experiments.reporting.figures import _slip_bound_figure, _slip_bound_rules, make_figures
from vsc.allocation_step import BOUND_RULES


def test_fig50_compares_every_rule_and_draws_the_configured_one(tmp_path):
    rule, frac, others = _slip_bound_rules()
    assert rule in BOUND_RULES and [lab.split(" ")[0] for lab, _ in others] == list(BOUND_RULES)
    fig = _slip_bound_figure(lambda mu, al: np.full((mu.size, al.size), 0.1), rule, others)
    assert len(fig.axes) == 4  # lines, map (+ colorbar), rules
    (tmp_path / "empty").mkdir()
    files = make_figures(tmp_path / "empty", tmp_path / "out", formats=("png",))
    assert (tmp_path / "out" / "fig50_slip_bound.png").exists(), files.skipped

"""The paper's numbers have one home (config/paper_results.yaml); evaluate and experiments read it."""

from herd_sim import paper_results as pr


def test_the_headline_success_is_the_fear_sweeps_value_at_fear_15():
    paper = pr.load_paper()
    assert pr.headline_success(paper, "filter-0", "complex") == 0.35
    assert pr.headline_success(paper, "filter-1", "simple") == 0.36
    assert pr.headline_success(paper, "fences-4-fixed", "simple") == 0.06
    assert pr.headline_success(paper, "filter-1", "dqn") == 0.96  # the paper's learned shepherd
    assert pr.headline_success(paper, "filter-0", "dqn-fallback") == 0.74


def test_no_headline_where_the_paper_reports_none():
    paper = pr.load_paper()
    assert pr.headline_success(paper, "filter-0", "strombom") is None
    assert pr.headline_success(paper, "open", "complex") is None
    assert pr.headline_success({}, "filter-0", "complex") is None

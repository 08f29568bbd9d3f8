"""The evaluation table names the seed set it played, marks the best constant policy and the best rule, gives
each policy's share of the way from the best constant policy to the planner, and sets the trained policy against
the planner too."""

from lanebus.actors.evaluation.evaluate import Episode, summarize
from lanebus.actors.evaluation.table import best_rule, format_eval, share


def _result(name: str, returns: list[float]) -> dict:
    return summarize(name, [Episode(r, 40, False, 20.0, 1) for r in returns]).as_dict()


RESULTS = [_result("dqn (greedy)", [31.0, 30.0, 32.0]), _result("always-stay", [28.0, 27.0, 29.0]),
           _result("always-left", [20.0, 21.0, 22.0]), _result("expert", [30.0, 29.5, 30.5]),
           _result("guard-decides", [30.5, 30.0, 31.0]), _result("planner", [33.0, 32.0, 34.0])]


def test_share_runs_from_the_best_constant_policy_to_the_planner():
    by_name = {r["policy"]: r for r in RESULTS}
    assert share(by_name["always-stay"], RESULTS) == 0.0 and share(by_name["planner"], RESULTS) == 1.0
    assert abs(share(by_name["dqn (greedy)"], RESULTS) - 0.6) < 1e-12  # (31 - 28) / (33 - 28)
    assert best_rule(RESULTS)["policy"] == "guard-decides"
    assert share(by_name["expert"], [r for r in RESULTS if r["policy"] != "planner"]) is None  # no ceiling


def test_the_table_names_its_seed_set_marks_and_compares():
    text = format_eval(RESULTS, first_seed=10_000)
    assert text.splitlines()[0].startswith("evaluation over 3 fixed seeds, seeds 10000..10002, the test set")
    rows = {line.split()[0]: line for line in text.splitlines()[2:8]}
    assert rows["dqn"].rstrip().endswith("60%") and rows["planner"].rstrip().endswith("100%")
    assert "always-stay *" in text and "guard-decides ^" in text
    assert "dqn (greedy) vs planner: -2.00" in text and "dqn (greedy) vs guard-decides: +0.50" in text
    dev = format_eval(RESULTS, first_seed=20_000)
    assert "seeds 20000..20002, the development set" in dev.splitlines()[0]

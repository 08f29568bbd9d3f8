"""--cores and --roles: the core list, where each role of a run goes, and the options' errors."""

import os

import pytest

from lanebus.common.config import ConfigError, HostConfig, format_cores, parse_cores
from lanebus.deploy.launch.placement import default_actor_count, plan_cores

ALLOWED = sorted(os.sched_getaffinity(0))


def test_core_lists_parse_in_the_order_given_each_core_once():
    assert parse_cores(str(ALLOWED[0])) == (ALLOWED[0],)
    if len(ALLOWED) >= 2 and ALLOWED[1] == ALLOWED[0] + 1:
        a, b = ALLOWED[0], ALLOWED[1]
        assert parse_cores(f"{a}-{b}") == (a, b)
        assert parse_cores(f"{b},{a}-{b}") == (b, a)
    assert format_cores((0, 1, 2, 5, 7, 8)) == "0-2,5,7-8"


@pytest.mark.parametrize("text", ["", "a", "1-", "3-1", "0,,1", "-2", "0-1-2"])
def test_a_malformed_core_list_names_the_flag_and_the_syntax(text):
    with pytest.raises(ConfigError, match=r"--cores .*write cores as 0-7 or 0,2,4-6"):
        parse_cores(text)


def test_cores_this_process_may_not_use_are_refused_with_those_it_may():
    beyond = max(ALLOWED) + 1
    with pytest.raises(ConfigError, match=rf"core\(s\) {beyond} are not available to this process; it may run on "
                                          rf"{format_cores(ALLOWED)}"):
        HostConfig(cores=f"{ALLOWED[0]},{beyond}")


def test_actors_get_a_core_each_and_the_learner_and_recorder_the_last_one():
    plan = plan_cores((0, 1, 2, 3), actors=3)
    assert plan.actors == ((0,), (1,), (2,)) and plan.learner == plan.recorder == (3,)
    assert "learner and recorder on core 3" in plan.note
    assert default_actor_count((4, 5, 6)) == 2 and default_actor_count((3,)) == 1


def test_as_many_actors_as_cores_get_one_each_and_the_learner_and_recorder_share_them_all():
    # a core of their own would leave the actors one core fewer: both actors of --cores 0-1 on one core
    plan = plan_cores((4, 5), actors=2)
    assert plan.actors == ((4,), (5,)) and plan.learner == plan.recorder == (4, 5)
    assert plan.note == "an actor on each of cores 4-5; the learner and recorder on all of them"
    plan = plan_cores((4, 5, 6), actors=5)  # more actors than cores: round-robin over all of them
    assert plan.actors == ((4,), (5,), (6,), (4,), (5,)) and plan.learner == (4, 5, 6)
    assert "round-robin (5 actors)" in plan.note


def test_one_core_is_shared_and_says_so():
    plan = plan_cores((1,), actors=2)
    assert plan.actors == ((1,), (1,)) and plan.learner == plan.recorder == (1,)
    assert plan.note.startswith("one core:")


def test_no_local_actors_leaves_every_core_to_the_learner_and_recorder():
    plan = plan_cores((0, 1), actors=0)
    assert plan.actors == () and plan.learner == plan.recorder == (0, 1)


@pytest.mark.parametrize("roles, message", [
    ("learner,actor", r"actor is not a role; choose from \['learner', 'recorder', 'actors'\]"),
    ("recorder,actors", r"must include learner"),
    (",", r"nothing is not a role"),
])
def test_bad_roles_name_the_choices(roles, message):
    with pytest.raises(ConfigError, match=message):
        HostConfig(roles=roles)


def test_roles_default_to_all_three():
    assert HostConfig().role_set == {"learner", "recorder", "actors"}
    assert HostConfig(roles="recorder, learner").role_set == {"learner", "recorder"}


def test_help_explains_cores_roles_and_the_wait(capsys):
    from lanebus.deploy.cli.commands import build_parser

    for verb, shown, hidden in [("train", ("--cores", "--roles", "--wait-s"), ()),
                                ("actor", ("--cores", "--wait-s", "--id"), ("--roles STR",)),
                                ("record", ("--cores", "--wait-s"), ("--roles STR",))]:
        with pytest.raises(SystemExit):
            build_parser().parse_args([verb, "--help"])
        out = capsys.readouterr().out
        assert all(flag in out for flag in shown) and not any(flag in out for flag in hidden), verb


def test_how_many_actors_a_run_has_and_how_many_start_here():
    from lanebus.common.config import RunConfig
    from lanebus.deploy.launch.launcher import _local_actors

    cfg, here = _local_actors(RunConfig(actor_ids=4), HostConfig(roles="learner,recorder"))
    assert (cfg.actors, here) == (4, 0)  # all join from elsewhere: the run's schedule counts --actor-ids
    cfg, here = _local_actors(RunConfig(actors=3), HostConfig())
    assert (cfg.actors, here) == (3, 3)
    cfg, here = _local_actors(RunConfig(), HostConfig(cores=str(ALLOWED[0])))
    assert (cfg.actors, here) == (1, 1)  # --cores with one core: one actor, sharing it

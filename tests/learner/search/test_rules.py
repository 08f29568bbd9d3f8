"""Policy search: ranks, ES and hill-climbing coefficients by hand, seeded perturbations, the fitness inbox."""

import math
import subprocess
import sys

import numpy as np
import pytest
import torch

from lanebus.common import perturbation
from lanebus.common.bus import wire
from lanebus.common.config import ConfigError, SearchConfig
from lanebus.common.networks import policy_network
from lanebus.learner.search.fitness_inbox import FitnessInbox
from lanebus.learner.search.rules import centered_ranks, es_coefficients, hillclimb_coefficients

NAN = math.nan


def test_centered_ranks_by_hand():
    # ranks 0, 2, 1, 3 of 4, scaled to [-0.5, 0.5]
    assert np.allclose(centered_ranks(np.array([10.0, 30.0, 20.0, 40.0])), [-0.5, 1 / 6, -1 / 6, 0.5])
    # the two 5s span ranks 2 and 3: both get 2.5
    assert np.allclose(centered_ranks(np.array([1.0, 5.0, 5.0, 2.0])), np.array([0, 2.5, 2.5, 1]) / 3 - 0.5)
    assert np.allclose(centered_ranks(np.array([500.0, 500.0, 500.0])), 0.0)
    assert centered_ranks(np.array([7.0])).tolist() == [0.0]


def test_es_coefficients_antithetic_by_hand():
    # all four scores [3, 0 | 1, 2] rank to [0.5, -0.5 | -1/6, 1/6]; w = [2/3, -2/3]; lr/(n*sigma) = 0.1/(2*0.5)
    c = es_coefficients(np.array([3.0, 0.0]), np.array([1.0, 2.0]), lr=0.1, sigma=0.5)
    assert np.allclose(c, [0.1 * 2 / 3, -0.1 * 2 / 3])
    # a pair with a missing score gets 0, and n counts only the complete pairs
    c = es_coefficients(np.array([3.0, NAN, 0.0]), np.array([1.0, 2.0, 2.0]), lr=0.1, sigma=0.5)
    assert np.allclose(c, [0.1 * 2 / 3, 0.0, -0.1 * 2 / 3])
    assert np.array_equal(es_coefficients(np.array([NAN, NAN]), np.array([1.0, 2.0]), 0.1, 0.5), [0.0, 0.0])
    # equal scores on both sides: no push along that eps
    assert es_coefficients(np.array([500.0, 9.0]), np.array([500.0, 3.0]), 0.1, 0.5)[0] == 0.0


def test_es_coefficients_one_sided_by_hand():
    # ranks [-0.5, 0.5, 0]; lr/(n*sigma) = 0.3/(3*1)
    assert np.allclose(es_coefficients(np.array([1.0, 3.0, 2.0]), None, lr=0.3, sigma=1.0), [-0.05, 0.05, 0.0])


def test_hillclimb_keeps_the_best_candidate_only_if_it_beats_the_incumbent():
    c, accepted = hillclimb_coefficients(np.array([1.0, 5.0, 3.0]), None, center=2.0, sigma=0.2)
    assert accepted and c.tolist() == [0.0, 0.2, 0.0]
    c, accepted = hillclimb_coefficients(np.array([1.0, 5.0]), np.array([6.0, 0.0]), center=2.0, sigma=0.2)
    assert accepted and c.tolist() == [-0.2, 0.0]  # the winner is theta - sigma*eps_0
    c, accepted = hillclimb_coefficients(np.array([1.0, 4.0]), None, center=4.0, sigma=0.2)
    assert not accepted and c.tolist() == [0.0, 0.0]  # a tie keeps the incumbent
    c, accepted = hillclimb_coefficients(np.array([NAN, 9.0, 9.0]), None, center=1.0, sigma=0.2)
    assert accepted and c.tolist() == [0.0, 0.2, 0.0]  # missing scores never win; ties go to the lower k
    assert not hillclimb_coefficients(np.array([9.0]), None, center=NAN, sigma=0.2)[1]


def test_noise_is_seeded_and_seeds_stay_in_the_32_bit_space():
    assert torch.equal(perturbation.noise(42, 100), perturbation.noise(42, 100))
    assert not torch.equal(perturbation.noise(42, 100), perturbation.noise(43, 100))
    assert perturbation.noise(0, 5).dtype == torch.float32
    with pytest.raises(ValueError, match="outside"):
        perturbation.noise(2**32, 5)  # torch would alias it to seed 0
    seeds = [perturbation.generation_seed(0, g, 64) for g in range(50)]
    assert len(set(seeds)) == 50 and all(0 <= s <= 2**32 - 64 for s in seeds)
    assert perturbation.env_seeds(0, 3, 2) == perturbation.env_seeds(0, 3, 2) != perturbation.env_seeds(0, 4, 2)


def test_flatten_and_load_flat_round_trip_and_candidates():
    net = policy_network((4,), 2, (8,))
    theta = perturbation.flatten(net)
    assert theta.shape == (4 * 8 + 8 + 8 * 2 + 2,)
    other = policy_network((4,), 2, (8,))
    perturbation.load_flat(other, theta)
    assert all(torch.equal(a, b) for a, b in zip(net.state_dict().values(), other.state_dict().values()))
    assert torch.equal(perturbation.candidate(theta, 5, 0, 0.1), theta)
    assert torch.allclose(perturbation.candidate(theta, 5, -1, 0.1), theta - 0.1 * perturbation.noise(5, theta.numel()))
    with pytest.raises(ValueError, match="parameters"):
        perturbation.load_flat(other, theta[:-1])


def test_advance_applies_decay_then_coefficients():
    theta = torch.ones(6)
    moved = perturbation.advance(theta, 10, [0.5, 0.0, -2.0], decay=0.25)
    expected = 0.75 * theta + 0.5 * perturbation.noise(10, 6) - 2.0 * perturbation.noise(12, 6)
    assert torch.allclose(moved, expected) and torch.equal(theta, torch.ones(6))


_ACTOR_SIDE = """
import sys, torch
from lanebus.common import perturbation
from lanebus.common.bus import wire
from lanebus.common.networks import policy_network
torch.manual_seed(3)
theta = perturbation.flatten(policy_network((4,), 2, (16,)))
for line in sys.stdin.read().split():
    gen = wire.decode("Generation", bytes.fromhex(line))
    theta = perturbation.advance(theta, gen.prev_base_seed, gen.prev_coefficients, gen.prev_decay)
print(theta.numpy().tobytes().hex())
"""


def test_two_independently_built_streams_give_bit_identical_theta():
    """The learner moves theta from its own numbers; another process only from Generation bytes."""
    torch.manual_seed(3)
    theta = perturbation.flatten(policy_network((4,), 2, (16,)))
    rng, messages = np.random.default_rng(0), []
    for g in range(1, 25):
        base = perturbation.generation_seed(3, g - 1, 16)
        coefficients = np.asarray(rng.normal(0.0, 0.05, 16) * (rng.random(16) < 0.7), np.float32)
        decay = float(np.float32(0.001 * (g % 3)))
        theta = perturbation.advance(theta, base, coefficients.tolist(), decay)
        messages.append(wire.encode(wire.Generation(generation=g, population=16, prev_base_seed=base,
                                                    prev_coefficients=coefficients.tolist(), prev_decay=decay)))
    res = subprocess.run([sys.executable, "-c", _ACTOR_SIDE], input=" ".join(m.hex() for m in messages),
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == theta.numpy().tobytes().hex()


def _gen(**kw):
    base = dict(generation=4, base_seed=100, population=3, sigma=0.1, antithetic=True, actors=2,
                episodes_per_candidate=1, evaluate_center=True)
    return wire.Generation(**{**base, **kw})


def test_every_candidate_has_exactly_one_actor_and_the_centre_rotates():
    gen = _gen()
    shares = [perturbation.assigned(gen, i) for i in range(2)]
    assert shares[0] == [(0, 1), (0, -1), (2, 1), (2, -1), (0, 0)]  # generation 4: the centre is actor 0's
    assert shares[1] == [(1, 1), (1, -1)]
    assert perturbation.owner(_gen(generation=5), 0, 0) == 1
    assert perturbation.items(_gen(antithetic=False, evaluate_center=False)) == [(0, 1), (1, 1), (2, 1)]


def _fitness(actor, k, sign, seq, generation=4, ret=1.0):
    return wire.Fitness(actor_id=actor, generation=generation, perturbation=k, sign=sign, episode_return=ret,
                        env_steps=10, seq=seq)


def test_fitness_inbox_keeps_first_scores_and_counts_stale_duplicate_and_gaps():
    inbox = FitnessInbox()
    inbox.open(_gen())
    inbox.on_message("lanebus/r/fitness/1", _fitness(1, 1, 1, seq=0, ret=3.0))
    inbox.on_message("lanebus/r/fitness/1", _fitness(1, 1, 1, seq=1, ret=9.0))      # duplicate
    inbox.on_message("lanebus/r/fitness/1", _fitness(1, 1, -1, seq=3, generation=3))  # stale, and seq 2 lost
    inbox.on_message("lanebus/r/fitness/0", _fitness(0, 0, 0, seq=0, ret=2.0))      # the centre
    assert {k: m.episode_return for k, m in inbox.scores().items()} == {(1, 1): 3.0, (0, 0): 2.0}
    stats = inbox.stats()
    assert (stats["duplicate"], stats["stale"], stats["seq_gaps"], stats["received"], stats["env_steps"]) == \
        (1, 1, 1, 4, 40)
    inbox.open(None)  # after the budget: everything is stale
    inbox.on_message("lanebus/r/fitness/0", _fitness(0, 2, 1, seq=1))
    assert inbox.stats()["stale"] == 2 and inbox.scores() == {}


@pytest.mark.parametrize("key, msg, kind", [
    ("lanebus/r/fitness/0", _fitness(1, 1, 1, 0), "actor_mismatch"),      # key and body disagree
    ("lanebus/r/fitness/0", _fitness(0, 1, 1, 0), "fitness_mismatch"),    # k=1 is actor 1's
    ("lanebus/r/fitness/1", _fitness(1, 7, 1, 0), "bad_fitness"),         # no such perturbation
    ("lanebus/r/fitness/0", _fitness(0, 0, 2, 0), "bad_fitness"),         # no such sign
    ("lanebus/r/fitness/0", _fitness(0, 0, 1, 0, ret=math.nan), "bad_fitness"),
])
def test_fitness_inbox_rejects_mismatched_scores_with_a_kind(key, msg, kind):
    inbox = FitnessInbox()
    inbox.open(_gen())
    with pytest.raises(wire.WireError) as exc:
        inbox.on_message(key, msg)
    assert exc.value.kind == kind and inbox.scores() == {}


def test_search_config_rejects_an_empty_population():
    with pytest.raises(ConfigError, match="--search.population 0 is out of range"):
        SearchConfig(population=0)


def test_a_search_actor_scores_a_candidate_over_its_seeds():
    from lanebus.actors.evaluation.evaluate import play_episode
    from lanebus.actors.rollout.policies import ConstantPolicy
    from lanebus.actors.search import score
    from lanebus.common.config import EnvConfig
    from lanebus.common.envs.factory import make_env

    env = make_env(EnvConfig(id="CartPole-v1"))
    mean, steps, crashed = score(env, ConstantPolicy(0), [3, 4])
    one, two = play_episode(env, ConstantPolicy(0), 3), play_episode(env, ConstantPolicy(0), 4)
    assert mean == (one.ret + two.ret) / 2 and steps == one.length + two.length and crashed is False

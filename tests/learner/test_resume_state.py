"""The learner's resume state round-trips exactly: networks, Adam's moments and steps, counters, RNG; a resumed
DQN trainer takes the same next update as the one that saved it; a truncated file is a clear ResumeError."""

import numpy as np
import pytest
import torch

from lanebus.common.config import DQNConfig
from lanebus.learner.dqn.trainer import DQNTrainer
from lanebus.learner.resume import ResumeError, ResumeState


def _trainer(seed=0):
    return DQNTrainer((4,), 2, DQNConfig(hidden=(16,), learning_starts=8, batch_size=8, weights_every=5), seed=seed)


def _feed(t, n, rng):
    obs = rng.standard_normal((n + 1, 4)).astype(np.float32)
    t.observe(type("M", (), {"terminated": False})(),
              {"observations": obs, "actions": rng.integers(0, 2, n), "rewards": rng.standard_normal(n).astype(np.float32)})


def test_a_resumed_dqn_trainer_continues_exactly(tmp_path):
    rng = np.random.default_rng(0)
    a = _trainer()
    _feed(a, 64, rng)
    a.train(max_updates=20)
    state = ResumeState()
    state.add_torch_rng()
    a.save_state(state)
    state.save(tmp_path / "resume.safetensors")
    assert not (tmp_path / "resume.safetensors.tmp").exists()  # written, then renamed into place

    b = _trainer(seed=99)  # other initial weights and RNG: everything must come from the file
    back = ResumeState.load(tmp_path / "resume.safetensors")
    back.load_torch_rng()
    b.load_state(back)
    b.replay = a.replay  # the learner refills replay from the archive; here: the same buffer
    assert (b.updates, b.version, b.inserted) == (a.updates, a.version, a.inserted) == (20, 4, 64)
    for x, y in zip(a.nets.q_target.parameters(), b.nets.q_target.parameters()):
        assert torch.equal(x, y)
    _feed(a, 8, np.random.default_rng(1))
    _feed(b, 8, np.random.default_rng(1))
    a.train(max_updates=3)
    b.train(max_updates=3)
    for x, y in zip(a.nets.q.parameters(), b.nets.q.parameters()):  # same batches, same Adam state
        assert torch.allclose(x, y, atol=1e-6)


def test_a_broken_resume_file_is_a_clear_error(tmp_path):
    path = tmp_path / "resume.safetensors"
    with pytest.raises(ResumeError, match="no resume state"):
        ResumeState.load(path)
    state = ResumeState()
    state.add_module("q", torch.nn.Linear(2, 1))
    state.save(path)
    path.write_bytes(path.read_bytes()[:40])
    with pytest.raises(ResumeError, match="not a readable resume state"):
        ResumeState.load(path)
    state.save(path)
    with pytest.raises(ResumeError, match="does not fit"):
        ResumeState.load(path).load_module("q", torch.nn.Linear(3, 1))


def test_train_resume_with_flags_that_change_the_network_is_refused_before_the_folder_is_touched(tmp_path):
    from lanebus.common.config import EnvConfig, RunConfig
    from lanebus.common.config.options import dumps_json
    from lanebus.deploy.launch.launcher import RunFailed, train
    from lanebus.learner.trainers import make_trainer

    cfg = RunConfig(env=EnvConfig(id="CartPole-v1"), dqn=DQNConfig(hidden=(32, 32)))
    state = ResumeState()
    make_trainer(cfg, (4,), 2).save_state(state)
    state.save(tmp_path / "resume.safetensors")
    (tmp_path / "config.json").write_text(dumps_json(cfg))
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    for changed, says in ((RunConfig(env=EnvConfig(id="Acrobot-v1"), dqn=cfg.dqn), "size mismatch for 1.weight"),
                          (RunConfig(env=cfg.env, dqn=DQNConfig(hidden=(64,))), "the resume state's 'q' does not fit"),
                          (RunConfig(env=cfg.env, algo="ppo"), "the resume state has no 'policy'")):
        with pytest.raises(RunFailed, match=rf"^--resume {tmp_path}: .*{says}.*; flags that change the env, the algo "
                                            r"or the network cannot apply to a saved state"):
            train(changed, quiet=True, resume=tmp_path)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before  # nothing written, no piece added

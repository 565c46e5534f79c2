"""The DQN pieces: the TD update on an MDP with known Q-values, the target network, the epsilon
schedule and the replay buffer."""

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from advdrive.agents import DQNConfig, Trainer
from advdrive.agents.dqn import ReplayBuffer, dqn_update, epsilon_at, q_network, td_targets


def test_td_update_converges_to_the_known_q_values_of_a_two_state_mdp():
    # state A: action 0 ends with +1; action 1 moves to B with 0. State B: either action ends with +2.
    # With gamma 0.9: Q(A,0) = 1, Q(A,1) = 0.9 * 2 = 1.8, Q(B,.) = 2.
    torch.manual_seed(0)
    a_state, b_state = [1.0, 0.0], [0.0, 1.0]
    batch = {
        "obs": torch.tensor([a_state, a_state, b_state, b_state]),
        "actions": torch.tensor([0, 1, 0, 1]),
        "rewards": torch.tensor([1.0, 0.0, 2.0, 2.0]),
        "dones": torch.tensor([1.0, 0.0, 1.0, 1.0]),
        "next_obs": torch.tensor([b_state, b_state, a_state, a_state]),
    }
    q, target = q_network(2, 2, hidden_sizes=()), q_network(2, 2, hidden_sizes=())
    target.load_state_dict(q.state_dict())
    opt = torch.optim.Adam(q.parameters(), lr=0.02)
    for step in range(3000):
        dqn_update(q, target, opt, batch, gamma=0.9, max_grad_norm=10.0)
        if step % 20 == 0:
            target.load_state_dict(q.state_dict())
    with torch.no_grad():
        values = q(torch.tensor([a_state, b_state]))
    np.testing.assert_allclose(values.numpy(), [[1.0, 1.8], [2.0, 2.0]], atol=0.02)


def test_td_targets_do_not_bootstrap_past_the_end_of_an_episode():
    target = q_network(1, 2, hidden_sizes=())
    with torch.no_grad():
        target[0].weight.fill_(0.0)
        target[0].bias.copy_(torch.tensor([3.0, 5.0]))
    batch = {"rewards": torch.tensor([1.0, 1.0]), "dones": torch.tensor([0.0, 1.0]),
             "next_obs": torch.zeros(2, 1)}
    np.testing.assert_allclose(td_targets(target, batch, 0.5).numpy(), [1.0 + 0.5 * 5.0, 1.0])


def test_epsilon_falls_linearly_from_0_1_to_0_02_then_stays():
    cfg = DQNConfig(episodes=1000, exploration_fraction=0.1)
    assert epsilon_at(0, cfg) == pytest.approx(0.1)
    assert epsilon_at(50, cfg) == pytest.approx(0.06)
    assert epsilon_at(100, cfg) == pytest.approx(0.02)
    assert epsilon_at(999, cfg) == pytest.approx(0.02)
    values = [epsilon_at(e, cfg) for e in range(200)]
    assert all(a >= b for a, b in zip(values, values[1:], strict=False))


def test_target_network_copies_the_online_network_every_target_update_steps(tmp_path):
    cfg = DQNConfig(episodes=50, num_envs=1, target_update_steps=10, learning_starts=0, train_frequency=1,
                    buffer_size=500, batch_size=4, learning_rate=1e-2)
    trainer = Trainer(cfg, tmp_path, progress=False)
    trainer.obs, trainer.infos = trainer.env.reset(seed=0)
    trainer.replay.start(trainer.obs.reshape(1, -1))

    def same():
        return all(torch.equal(a, b) for a, b in zip(trainer.q_net.state_dict().values(),
                                                     trainer.target_net.state_dict().values(), strict=False))

    syncs = 0
    for _ in range(60):
        before = trainer.env_steps
        trainer.step()
        if trainer.env_steps // 10 > before // 10:
            assert same(), f"target not synced at env step {trainer.env_steps}"
            syncs += 1
        elif trainer.updates > 0 and trainer.env_steps % 10 != 0:
            assert not same(), f"target synced off schedule at env step {trainer.env_steps}"
    assert syncs >= 4


def test_config_rejects_bad_values_and_unknown_keys():
    with pytest.raises(ValueError, match="agent.*one of"):
        DQNConfig(agent="ours-p9")
    with pytest.raises(ValueError, match="gamma"):
        DQNConfig(gamma=1.5)
    with pytest.raises(ValueError, match="did you mean batch_size"):
        DQNConfig.from_dict({"batch_sise": 3})
    cfg = DQNConfig(agent="ours-p3", hidden_sizes=(64, 64))
    assert DQNConfig.from_dict(cfg.to_dict()) == cfg
    assert cfg.n_actions == 5


@settings(max_examples=25, deadline=None)
@given(n_envs=st.integers(1, 4), capacity=st.integers(4, 40), steps=st.integers(1, 60), seed=st.integers(0, 99))
def test_replay_samples_only_real_consecutive_transitions(n_envs, capacity, steps, seed):
    """Frame value = 1000 * t + env: a sampled pair must be (t, t + 1) of one env, never an autoreset."""
    rng = np.random.default_rng(seed)
    buf = ReplayBuffer(capacity, n_envs, obs_size=1)
    envs = np.arange(n_envs)
    buf.start((envs).astype(np.float32)[:, None])
    valid_flags = {}
    for t in range(steps):
        valid = rng.random(n_envs) < 0.8
        valid_flags.update({(t, e): bool(valid[e]) for e in envs})
        buf.add(np.full(n_envs, t % 4), np.full(n_envs, float(t)), np.zeros(n_envs, bool), valid,
                (1000.0 * (t + 1) + envs).astype(np.float32)[:, None])
    if len(buf) == 0:
        return
    batch = buf.sample(64, rng)
    obs, nxt = batch["obs"].numpy()[:, 0], batch["next_obs"].numpy()[:, 0]
    t, e = (obs // 1000).astype(int), (obs % 1000).astype(int)
    np.testing.assert_array_equal(nxt, obs + 1000.0)
    np.testing.assert_array_equal(batch["rewards"].numpy(), t)
    assert all(valid_flags[(ti, ei)] for ti, ei in zip(t, e, strict=False))
    assert t.min() >= steps - (buf.rows - 1), "sampled a transition older than the capacity"

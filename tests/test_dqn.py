"""The DQN pieces: the TD update on an MDP with known Q-values, the target network, the epsilon
schedule and the replay buffer."""

import copy
import dataclasses

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from advdrive.agents import DQNConfig, Trainer, load_model, train, train_seeds
from advdrive.agents.networks import StackedQ, fresh_networks, q_network
from advdrive.agents.replay import ReplayBuffer, sample_stacked
from advdrive.agents.runs import check_memory
from advdrive.agents.update import dqn_update, epsilon_at, option_bonus_at, td_targets
from advdrive.sim.layout import N_ACTIONS


def make_optimizer(online, cfg):
    return torch.optim.Adam(online.parameters, lr=cfg.learning_rate, fused=True)


def _stack(*nets):
    return StackedQ.from_networks(nets)


def test_td_update_converges_to_the_known_q_values_of_two_mdps_learned_side_by_side():
    # state A: action 0 ends with +1 (learner 1: +3); action 1 moves to B with 0. State B: either action
    # ends with +2. With gamma 0.9: Q(A,0) = 1 (3), Q(A,1) = 0.9 * 2 = 1.8, Q(B,.) = 2.
    torch.manual_seed(0)
    a_state, b_state = [1.0, 0.0], [0.0, 1.0]
    one = {"obs": torch.tensor([a_state, a_state, b_state, b_state]), "actions": torch.tensor([0, 1, 0, 1]),
           "rewards": torch.tensor([1.0, 0.0, 2.0, 2.0]), "dones": torch.tensor([1.0, 0.0, 1.0, 1.0]),
           "next_obs": torch.tensor([b_state, b_state, a_state, a_state])}
    batch = {k: torch.stack([v, v]) for k, v in one.items()}
    batch["rewards"][1, 0] = 3.0
    nets = [q_network(2, 2, hidden_sizes=()) for _ in range(2)]
    online, target = _stack(*nets), _stack(*nets)
    opt = torch.optim.Adam(online.parameters, lr=0.02)
    for step in range(3000):
        dqn_update(online, target, opt, batch, gamma=0.9, max_grad_norm=10.0)
        if step % 20 == 0:
            target.copy_from(online)
    with torch.no_grad():
        values = online(torch.tensor([[a_state, b_state]] * 2))
    np.testing.assert_allclose(values.numpy(), [[[1.0, 1.8], [2.0, 2.0]], [[3.0, 1.8], [2.0, 2.0]]], atol=0.02)


def _reference_update(net, target, optimizer, batch, gamma, max_grad_norm):
    """One unstacked network's DQN update, written with PyTorch's own pieces: the oracle."""
    q_taken = net(batch["obs"]).gather(1, batch["actions"].unsqueeze(1)).squeeze(1)
    with torch.no_grad():
        y = batch["rewards"] + gamma * (1.0 - batch["dones"]) * target(batch["next_obs"]).max(dim=1).values
    loss = torch.nn.functional.smooth_l1_loss(q_taken, y)
    optimizer.zero_grad()
    loss.backward()
    torch.nn.utils.clip_grad_norm_(net.parameters(), max_grad_norm)
    optimizer.step()


def _random_batch(k, b=32, n_in=500, n_actions=5, seed=0):
    g = torch.Generator().manual_seed(seed)
    return {"obs": torch.rand(k, b, n_in, generator=g), "next_obs": torch.rand(k, b, n_in, generator=g),
            "actions": torch.randint(0, n_actions, (k, b), generator=g),
            "rewards": 10 * torch.randn(k, b, generator=g), "dones": (torch.rand(k, b, generator=g) < 0.2).float()}


@pytest.mark.parametrize("max_grad_norm", [10.0, 0.05])  # 0.05: the clip binds, differently per learner
def test_each_learners_stacked_update_equals_one_unstacked_networks_update(max_grad_norm):
    cfgs = [DQNConfig(agent="ours-p1", seed=s) for s in (0, 1, 2, 3)]
    nets = fresh_networks(cfgs)
    online, target = StackedQ.from_networks(nets), StackedQ.from_networks(nets)
    opt = make_optimizer(online, cfgs[0])
    refs = [copy.deepcopy(n) for n in nets]
    ref_targets = [copy.deepcopy(n) for n in nets]
    ref_opts = [torch.optim.Adam(n.parameters(), lr=cfgs[0].learning_rate, fused=True) for n in refs]
    for step in range(3):
        batch = _random_batch(4, seed=step)
        dqn_update(online, target, opt, batch, 0.99, max_grad_norm)
        for k in range(4):
            _reference_update(refs[k], ref_targets[k], ref_opts[k], {n: v[k] for n, v in batch.items()}, 0.99,
                              max_grad_norm)
    for k in range(4):
        mine = online.state_dict(k)
        for name, value in refs[k].state_dict().items():
            torch.testing.assert_close(mine[name], value, atol=1e-6, rtol=0)


def test_changing_one_learners_data_leaves_the_others_bit_identical():
    cfgs = [DQNConfig(seed=s) for s in (0, 1, 2)]
    runs = []
    for poison in (False, True):
        nets = fresh_networks(cfgs)
        online, target = StackedQ.from_networks(nets), StackedQ.from_networks(nets)
        opt = make_optimizer(online, cfgs[0])
        for step in range(5):
            batch = _random_batch(3, n_actions=4, seed=step)
            if poison:  # learner 1 sees other data, with rewards large enough to make its clip bind
                batch["obs"][1] = torch.rand(32, 500)
                batch["rewards"][1] *= 1000
            dqn_update(online, target, opt, batch, 0.99, 10.0)
        runs.append([online.state_dict(k) for k in range(3)])
    for k in (0, 2):
        assert all(torch.equal(runs[0][k][n], runs[1][k][n]) for n in runs[0][k])
    assert not all(torch.equal(runs[0][1][n], runs[1][1][n]) for n in runs[0][1])


def test_td_targets_do_not_bootstrap_past_the_end_of_an_episode():
    net = q_network(1, 2, hidden_sizes=())
    with torch.no_grad():
        net[0].weight.fill_(0.0)
        net[0].bias.copy_(torch.tensor([3.0, 5.0]))
    batch = {"rewards": torch.tensor([[1.0, 1.0]]), "dones": torch.tensor([[0.0, 1.0]]),
             "next_obs": torch.zeros(1, 2, 1)}
    np.testing.assert_allclose(td_targets(_stack(net), batch, 0.5).numpy(), [[1.0 + 0.5 * 5.0, 1.0]])


def test_epsilon_falls_linearly_from_0_1_to_0_02_then_stays():
    cfg = DQNConfig(episodes=1000, exploration_fraction=0.1)
    assert epsilon_at(0, cfg) == pytest.approx(0.1)
    assert epsilon_at(50, cfg) == pytest.approx(0.06)
    assert epsilon_at(100, cfg) == pytest.approx(0.02)
    assert epsilon_at(999, cfg) == pytest.approx(0.02)
    values = [epsilon_at(e, cfg) for e in range(200)]
    assert all(a >= b for a, b in zip(values, values[1:], strict=False))


def test_an_option_bonus_makes_the_learner_ask_its_planner_while_it_lasts_and_fades_to_nothing(tmp_path):
    with pytest.raises(ValueError, match="option_bonus.*'primitive' has no planner"):
        DQNConfig(agent="primitive", option_bonus=1.0)
    cfg = DQNConfig(agent="ours-p1", episodes=100, option_bonus=50.0, epsilon_start=0.0, epsilon_end=0.0,
                    num_envs=4, buffer_size=500, batch_size=4)
    assert [option_bonus_at(e, cfg) for e in (0, 50, 100, 200)] == pytest.approx([50.0, 25.0, 0.0, 0.0])
    plain = dataclasses.replace(cfg, option_bonus=0.0)
    trainers = [Trainer([c, dataclasses.replace(c, seed=1)], [tmp_path / f"{i}a", tmp_path / f"{i}b"], progress=False)
                for i, c in enumerate((plain, cfg))]
    q = trainers[0].online(torch.from_numpy(trainers[0].obs.reshape(2, 4, -1))).detach()
    assert (q.argmax(dim=2) < N_ACTIONS).any()  # untrained, the plain learner picks primitives somewhere
    assert (trainers[0].act(trainers[0].obs) == q.argmax(dim=2).reshape(-1).numpy()).all()
    assert (trainers[1].act(trainers[1].obs) == N_ACTIONS).all()  # the same network with the bonus: P1 everywhere
    for learner in trainers[1].learners:  # at the last episode the bonus is gone: it acts as the plain learner
        learner.log = [{}] * cfg.episodes
    assert (trainers[1].act(trainers[1].obs) == trainers[0].act(trainers[0].obs)).all()


def test_target_network_copies_the_online_network_every_target_update_steps(tmp_path):
    cfg = DQNConfig(episodes=50, num_envs=1, target_update_steps=10, learning_starts=0, train_frequency=1,
                    buffer_size=500, batch_size=4, learning_rate=1e-2)
    trainer = Trainer([cfg, dataclasses.replace(cfg, seed=1)], [tmp_path / "a", tmp_path / "b"], progress=False)

    def same(k):
        return all(torch.equal(a, b) for a, b in zip(trainer.online.state_dict(k).values(),
                                                     trainer.target.state_dict(k).values(), strict=True))

    syncs = 0
    for _ in range(60):
        trainer.step()
        steps = trainer.vector_steps * cfg.num_envs
        for k in range(2):
            if steps % 10 == 0:
                assert same(k), f"target not synced at env step {steps}"
            else:
                assert not same(k), f"target synced off schedule at env step {steps}"
        syncs += steps % 10 == 0
    assert syncs == 6


STACK_SMALL = dict(episodes=30, buffer_size=2_000, learning_starts=100, num_envs=4)


@pytest.mark.parametrize(("agent", "options"), [
    ("primitive", {}), ("ours-p1", {}), ("ours-p3", {}),
    ("primitive", {"dueling": True, "target_polyak": 0.01, "hidden_sizes": (16,), "munchausen_alpha": 0.9}),
    ("primitive", {"prioritized_replay": True, "n_step": 3, "double_dqn": True}),
])
def test_a_learner_in_a_stack_trains_bit_for_bit_as_it_does_alone(tmp_path, agent, options):
    """Same log and the same weights to the last bit, alone or with two others (StackedParameter)."""
    cfg = DQNConfig(agent=agent, seed=1, **{**STACK_SMALL, **({"episodes": 12} if agent == "ours-p3" else {})},
                    **options)  # P3 plans for a while: fewer episodes
    alone = train(cfg, tmp_path / "alone", progress=False)
    logs = train_seeds([dataclasses.replace(cfg, seed=s) for s in (0, 1, 2)],
                       [tmp_path / f"seed{s}" for s in (0, 1, 2)], progress=False)
    assert logs[1] == alone
    assert logs[0] != logs[1] != logs[2]
    a, _ = load_model(tmp_path / "alone")
    b, _ = load_model(tmp_path / "seed1")
    assert all(torch.equal(b.state_dict()[name], value) for name, value in a.state_dict().items())


def test_learners_in_one_stack_must_differ_only_by_seed(tmp_path):
    with pytest.raises(ValueError, match="differ only by seed"):
        train_seeds([DQNConfig(seed=0), DQNConfig(seed=1, batch_size=64)], [tmp_path / "a", tmp_path / "b"])
    with pytest.raises(ValueError, match="distinct seeds"):
        train_seeds([DQNConfig(seed=0), DQNConfig(seed=0)], [tmp_path / "a", tmp_path / "b"])


def test_more_learners_than_memory_holds_are_refused_before_any_work():
    with pytest.raises(ValueError, match=r"16 learner\(s\).*GiB of replay memory.*fewer seeds"):
        check_memory(DQNConfig(), 16, available=24 * 2**30)
    check_memory(DQNConfig(), 8, available=24 * 2**30)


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
    batch = sample_stacked([buf], [rng], 64)  # the sampler training uses
    obs, nxt = batch["obs"][0].numpy()[:, 0], batch["next_obs"][0].numpy()[:, 0]
    t, e = (obs // 1000).astype(int), (obs % 1000).astype(int)
    np.testing.assert_array_equal(nxt, obs + 1000.0)
    np.testing.assert_array_equal(batch["rewards"][0].numpy(), t)
    assert all(valid_flags[(ti, ei)] for ti, ei in zip(t, e, strict=False))
    assert t.min() >= steps - (buf.rows - 1), "sampled a transition older than the capacity"


# ---- learner options (off in the paper's preset) ---------------------------------------------
def test_n_step_returns_stop_at_the_end_of_an_episode_and_at_the_newest_transition():
    buf = ReplayBuffer(100, 1, obs_size=1)
    buf.start(np.zeros((1, 1), np.float32))
    # one env: rewards 1, 2, 3 (episode ends after the 3rd), the autoreset row, then 10, 20 (newest)
    for t, (r, done, valid) in enumerate([(1, 0, 1), (2, 0, 1), (3, 1, 1), (0, 0, 0), (10, 0, 1), (20, 0, 1)]):
        buf.add(np.zeros(1), np.array([r], np.float32), np.array([bool(done)]), np.array([bool(valid)]),
                np.full((1, 1), t + 1, np.float32))
    rows, envs = np.array([0, 1, 4, 5]), np.zeros(4, dtype=np.int64)
    total, ended, last, discount = buf.n_step(rows, envs, 3, 0.5)
    np.testing.assert_allclose(total, [1 + 0.5 * 2 + 0.25 * 3, 2 + 0.5 * 3, 10 + 0.5 * 20, 20])
    np.testing.assert_array_equal(ended, [True, True, False, False])
    np.testing.assert_array_equal(last, [3, 3, 6, 6])  # bootstrap rows: the terminal obs, or the newest obs
    np.testing.assert_allclose(discount, [0.125, 0.25, 0.25, 0.5])
    one = buf.n_step(rows, envs, 1, 0.5)  # n = 1 is the plain transition
    np.testing.assert_allclose(one[0], buf.rewards[rows, 0])
    np.testing.assert_array_equal(one[2], rows + 1)


def _the_short_episode_buffer():
    """One env: rewards 1, 2, 3 (the episode ends after the 3rd), the autoreset row, then 10, 20 (the newest);
    each next observation is its step number, so a bootstrap row's observation says which it is."""
    buf = ReplayBuffer(100, 1, obs_size=1)
    buf.start(np.zeros((1, 1), np.float32))
    for t, (r, done, valid) in enumerate([(1, 0, 1), (2, 0, 1), (3, 1, 1), (0, 0, 0), (10, 0, 1), (20, 0, 1)]):
        buf.add(np.zeros(1), np.array([r], np.float32), np.array([bool(done)]), np.array([bool(valid)]),
                np.full((1, 1), t + 1, np.float32))
    return buf


def test_the_returns_of_every_step_end_in_the_n_step_return_and_repeat_once_stopped():
    buf = _the_short_episode_buffer()
    rows, envs = np.array([0, 1, 4, 5]), np.zeros(4, dtype=np.int64)
    total, ended, last, discount = buf.n_step(rows, envs, 3, 0.5, every_step=True)
    np.testing.assert_allclose(total[0], [1, 1 + 0.5 * 2, 1 + 0.5 * 2 + 0.25 * 3])
    np.testing.assert_allclose(total[1], [2, 2 + 0.5 * 3, 2 + 0.5 * 3])  # ended at its 2nd step: repeats
    np.testing.assert_allclose(total[3], [20, 20, 20])  # the newest transition: nothing after it yet
    np.testing.assert_array_equal(ended[1], [False, True, True])
    np.testing.assert_array_equal(last[0], [1, 2, 3])
    np.testing.assert_allclose(discount[2], [0.5, 0.25, 0.25])
    plain = buf.n_step(rows, envs, 3, 0.5)
    for every, final in zip((total, ended, last, discount), plain, strict=True):
        np.testing.assert_array_equal(every[:, -1], final)


def test_the_lambda_return_mixes_the_step_returns_and_spans_one_to_n_steps():
    from advdrive.agents.update import lambda_mixture

    returns = torch.tensor([[[1.0, 2.0, 4.0]]])
    assert lambda_mixture(returns, 0.0).item() == 1.0  # lambda 0: the one-step return
    assert lambda_mixture(returns, 1.0).item() == 4.0  # lambda 1: the n-step return
    assert lambda_mixture(returns, 0.5).item() == pytest.approx(0.5 * 1 + 0.25 * 2 + 0.25 * 4)
    # in a TD target: Q = (3, 5) everywhere, gamma 0.5, on the buffer above; transition 0's step returns
    # are 1 + 0.5 * 5, 2 + 0.25 * 5 and 2.75 (its episode ends at the 3rd step: no bootstrap); transition 1's
    # are 2 + 0.5 * 5, then 3.5 twice (it ends at its 2nd)
    buf = _the_short_episode_buffer()
    rows, envs = np.array([0, 1]), np.zeros(2, dtype=np.int64)
    total, ended, last, discount = buf.n_step(rows, envs, 3, 0.5, every_step=True)
    batch = {"rewards": torch.tensor(total[None], dtype=torch.float32),
             "dones": torch.tensor(ended[None], dtype=torch.float32),
             "discounts": torch.tensor(discount[None], dtype=torch.float32),
             "next_obs": torch.tensor(buf.obs[last, envs[:, None]][None])}
    target = _two_action_target(3.0, 5.0)
    y = td_targets(target, batch, 0.5, return_lambda=0.5)[0]
    torch.testing.assert_close(y, torch.tensor([0.5 * 3.5 + 0.25 * 3.25 + 0.25 * 2.75, 0.5 * 4.5 + 0.5 * 3.5]))
    one_step = {k: v[:, :, 0] for k, v in batch.items()}
    torch.testing.assert_close(td_targets(target, batch, 0.5, return_lambda=0.0), td_targets(target, one_step, 0.5))


def test_lambda_returns_train_other_weights_than_the_n_step_return_and_need_n_step(tmp_path):
    with pytest.raises(ValueError, match="return_lambda.*n_step > 1.*n_step=1"):
        DQNConfig(agent="primitive", return_lambda=0.9)
    small = dict(agent="primitive", seed=2, episodes=8, n_step=4, buffer_size=2_000, learning_starts=50, num_envs=2)
    train(DQNConfig(**small, return_lambda=0.8), tmp_path / "lambda", progress=False)
    train(DQNConfig(**small), tmp_path / "n_step", progress=False)
    mixed, plain = (load_model(tmp_path / d)[0].state_dict() for d in ("lambda", "n_step"))
    assert not all(torch.equal(mixed[k], plain[k]) for k in plain)  # the every-step targets reached the update


def test_an_option_prior_makes_the_untrained_agent_ask_its_planner_and_only_moves_the_planner_outputs():
    with pytest.raises(ValueError, match="option_prior.*'primitive' has no planner.*ours-p1"):
        DQNConfig(agent="primitive", option_prior=1.0)
    obs = torch.randn(256, DQNConfig().obs_size)
    for dueling in (False, True):
        plain, trusting = (fresh_networks([DQNConfig(agent="ours-p3", seed=4, dueling=dueling, option_prior=prior)])[0]
                           for prior in (0.0, 5.0))
        q, q_trust = plain(obs), trusting(obs)
        assert (q_trust.argmax(dim=1) == N_ACTIONS).all()  # P3, the one planner action, everywhere
        shift = q_trust - q  # the same network otherwise (same seed): only the planner output moved
        torch.testing.assert_close(shift[:, :N_ACTIONS], torch.full_like(shift[:, :N_ACTIONS],
                                                                         -5.0 / 5 if dueling else 0.0))
        torch.testing.assert_close(shift[:, N_ACTIONS], torch.full_like(shift[:, N_ACTIONS], 5.0 * 4 / 5 if dueling
                                                                        else 5.0))


def test_double_dqn_values_the_online_choice_with_the_target_network():
    online, target = q_network(1, 2, hidden_sizes=()), q_network(1, 2, hidden_sizes=())
    with torch.no_grad():
        for net, bias in ((online, [0.0, 1.0]), (target, [5.0, 3.0])):
            net[0].weight.fill_(0.0)
            net[0].bias.copy_(torch.tensor(bias))
    batch = {"rewards": torch.zeros(1, 1), "dones": torch.zeros(1, 1), "next_obs": torch.zeros(1, 1, 1)}
    assert td_targets(_stack(target), batch, 1.0).item() == 5.0  # max over the target's own values
    assert td_targets(_stack(target), batch, 1.0, online=_stack(online)).item() == 3.0  # online picks action 1


def test_dueling_network_round_trips_through_a_checkpoint_and_centres_advantages(tmp_path):
    cfg = DQNConfig(agent="ours-p1", dueling=True, episodes=4, num_envs=2, buffer_size=500, learning_starts=50)
    train(cfg, tmp_path, progress=False)
    net, loaded = load_model(tmp_path)
    assert loaded.dueling and net[-2].out_features == cfg.n_actions + 1
    x = torch.rand(3, cfg.obs_size)
    raw = net[:-1](x)
    torch.testing.assert_close(net(x), raw[:, -1:] + raw[:, :-1] - raw[:, :-1].mean(dim=1, keepdim=True))
    torch.testing.assert_close(StackedQ.from_networks([net])(x[None])[0], net(x))


def test_polyak_targets_move_a_fraction_tau_toward_the_online_network():
    a, b = q_network(3, 2, (4,)), q_network(3, 2, (4,))
    online, target = _stack(a), _stack(b)
    before = {k: v.clone() for k, v in target.state_dict(0).items()}
    target.blend_from(online, 0.25)
    for name, value in target.state_dict(0).items():
        torch.testing.assert_close(value, before[name] + 0.25 * (online.state_dict(0)[name] - before[name]))


def test_advantage_learning_lowers_the_target_of_an_action_by_its_gap_to_the_best():
    """Bellemare et al. 2016: y - alpha * (max_b Q(s, b) - Q(s, a)), by the target network at s."""
    from advdrive.agents.update import advantage_gap

    target = q_network(1, 2, hidden_sizes=())
    with torch.no_grad():
        target[0].weight.fill_(0.0)
        target[0].bias.copy_(torch.tensor([5.0, 3.0]))
    batch = {"obs": torch.zeros(1, 2, 1), "actions": torch.tensor([[0, 1]])}
    assert advantage_gap(_stack(target), batch).tolist() == [[0.0, 2.0]]  # the best action loses nothing


def test_advantage_learning_widens_the_action_gap_of_a_one_state_bandit():
    """One state, rewards 1 and 0.9, episodes of one step: DQN's gap is 0.1, advantage learning's 0.1 / (1 - alpha)."""
    gaps = {}
    for alpha in (0.0, 0.5):
        torch.manual_seed(0)
        online = _stack(q_network(1, 2, hidden_sizes=()))
        target = _stack(q_network(1, 2, hidden_sizes=()))
        opt = torch.optim.Adam(online.parameters, lr=0.05)
        batch = {"obs": torch.ones(1, 64, 1), "actions": torch.arange(64).remainder(2)[None],
                 "rewards": torch.where(torch.arange(64).remainder(2) == 0, 1.0, 0.9)[None],
                 "dones": torch.ones(1, 64), "next_obs": torch.ones(1, 64, 1)}
        for step in range(800):
            dqn_update(online, target, opt, batch, 0.9, 10.0, advantage_alpha=alpha)
            if step % 10 == 0:
                target.copy_from(online)
        with torch.no_grad():
            q = online(torch.ones(1, 1, 1))[0, 0]
        gaps[alpha] = float(q[0] - q[1])
    assert gaps[0.0] == pytest.approx(0.1, abs=0.01)
    assert gaps[0.5] == pytest.approx(0.2, abs=0.02)


def _two_action_target(q0: float, q1: float):
    """A target network that values every state at (q0, q1)."""
    net = q_network(1, 2, hidden_sizes=())
    with torch.no_grad():
        net[0].weight.fill_(0.0)
        net[0].bias.copy_(torch.tensor([q0, q1]))
    return _stack(net)


def test_munchausen_target_of_a_hand_built_state():
    """Q = (5, 3) everywhere, tau = 1: log pi = (-0.127, -2.127), the second clipped at -1; the soft value
    is tau * logsumexp(Q / tau) = 5.127. Action 0, r = 1, gamma 0.5, alpha 0.9: 1 - 0.114 + 2.563."""
    from advdrive.agents.update import munchausen_targets

    batch = {"obs": torch.zeros(1, 3, 1), "next_obs": torch.zeros(1, 3, 1), "actions": torch.tensor([[0, 1, 1]]),
             "rewards": torch.ones(1, 3), "dones": torch.tensor([[0.0, 0.0, 1.0]])}
    y = munchausen_targets(_two_action_target(5.0, 3.0), batch, 0.5, alpha=0.9, tau=1.0)[0]
    soft = float(torch.logsumexp(torch.tensor([5.0, 3.0]), 0))
    log_pi0 = 5.0 - soft
    torch.testing.assert_close(y, torch.tensor([1 + 0.9 * log_pi0 + 0.5 * soft, 1 - 0.9 + 0.5 * soft, 1 - 0.9]))


@settings(max_examples=25, deadline=None)
@given(q0=st.floats(-10, 10), q1=st.floats(-10, 10), gamma=st.floats(0.0, 0.999))
def test_munchausen_without_its_bonus_at_a_cold_temperature_is_the_dqn_target(q0, q1, gamma):
    from advdrive.agents.update import munchausen_targets

    target = _two_action_target(q0, q1)
    batch = {"obs": torch.zeros(1, 2, 1), "next_obs": torch.zeros(1, 2, 1), "actions": torch.tensor([[0, 1]]),
             "rewards": torch.tensor([[0.5, -1.0]]), "dones": torch.zeros(1, 2)}
    torch.testing.assert_close(munchausen_targets(target, batch, gamma, alpha=0.0, tau=1e-4),
                               td_targets(target, batch, gamma), atol=1e-3, rtol=0)


def test_munchausen_is_refused_beside_the_other_target_rules():
    with pytest.raises(ValueError, match="munchausen_alpha.*double_dqn=True"):
        DQNConfig(agent="primitive", munchausen_alpha=0.9, double_dqn=True)
    with pytest.raises(ValueError, match="munchausen_alpha.*advantage_alpha=0.5"):
        DQNConfig(agent="primitive", munchausen_alpha=0.9, advantage_alpha=0.5)


def test_a_learner_started_from_a_trained_run_starts_with_its_weights_online_and_target(tmp_path):
    small = dict(episodes=4, num_envs=2, buffer_size=500, learning_starts=50, hidden_sizes=(16,))
    for seed in (0, 1):
        train(DQNConfig(seed=seed, decision_interval=8, **small), tmp_path / f"coarse{seed}", progress=False)
    cfgs = [DQNConfig(seed=s, init_from=str(tmp_path / "coarse{seed}"), **small) for s in (0, 1)]
    trainer = Trainer(cfgs, [tmp_path / "fine0", tmp_path / "fine1"], progress=False)
    for k in range(2):
        trained, _ = load_model(tmp_path / f"coarse{k}")
        for stack in (trainer.online, trainer.target):
            assert all(torch.equal(stack.state_dict(k)[n], v) for n, v in trained.state_dict().items())
    fresh = Trainer([dataclasses.replace(cfgs[0], init_from="")], [tmp_path / "fresh"], progress=False)
    assert not torch.equal(fresh.online.state_dict(0)["0.weight"], trainer.online.state_dict(0)["0.weight"])
    with pytest.raises(ValueError, match=r"init_from=.*coarse0.*differs.*agent.*same agent"):
        Trainer([DQNConfig(agent="ours-p1", init_from=str(tmp_path / "coarse0"), **small)], [tmp_path / "x"],
                progress=False)
    with pytest.raises(ValueError, match=r"init_from=.*hidden_sizes"):
        Trainer([DQNConfig(init_from=str(tmp_path / "coarse0"), **{**small, "hidden_sizes": (8,)})],
                [tmp_path / "y"], progress=False)

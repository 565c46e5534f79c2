"""P1 and P2 on hand-built scenes with a known right answer, and the planner API."""

import gymnasium as gym
import numpy as np
import pytest

import advdrive
from advdrive.planners import P1, P2, Planner, make_planner
from advdrive.planners.p2 import StoppingDistances
from scenes import PlacedVehicle, Scene, start

ACCELERATE, NO_ACTION, DECELERATE, SWITCH_RIGHT = range(4)


def decide(planner_cls, scene, **params):
    env, obs, info = start(scene)
    return planner_cls(env.unwrapped.config, **params)(obs, info)


def car(lane, dy_m, speed_kmh, **kw):
    return PlacedVehicle(lane=lane, dy_m=dy_m, speed_kmh=speed_kmh, **kw)


ALONGSIDE_RIGHT = car(1, 0.0, 60)  # blocks the right lane of an ego in lane 0


@pytest.mark.parametrize("planner", [P1, P2])
def test_clear_right_lane_gives_switch_right(planner):
    assert decide(planner, Scene(ego_lane=0, ego_speed_kmh=60)) == SWITCH_RIGHT
    assert decide(planner, Scene(ego_lane=2, ego_speed_kmh=60, others=(car(0, 30, 60), car(2, 40, 60)))) == SWITCH_RIGHT


@pytest.mark.parametrize("planner", [P1, P2])
def test_car_alongside_in_the_right_lane_blocks_the_switch(planner):
    # no switch, and with nobody ahead the ego drives on toward the speed limit
    assert decide(planner, Scene(ego_lane=0, others=(ALONGSIDE_RIGHT,))) == ACCELERATE


@pytest.mark.parametrize("planner", [P1, P2])
def test_car_3_m_behind_in_the_right_lane_blocks_the_switch(planner):
    scene = Scene(ego_lane=0, ego_speed_kmh=50, others=(car(1, -7.0, 80),))
    assert decide(planner, scene) == ACCELERATE  # waits for the car to pass, nobody ahead


@pytest.mark.parametrize("planner", [P1, P2])
def test_slow_car_close_ahead_with_the_right_lane_blocked_gives_deceleration(planner):
    scene = Scene(ego_lane=0, ego_speed_kmh=60, others=(car(0, 10.0, 20), ALONGSIDE_RIGHT))
    assert decide(planner, scene) == DECELERATE


@pytest.mark.parametrize("planner", [P1, P2])
def test_nobody_ahead_and_right_lane_occupied_drives_toward_the_speed_limit(planner):
    assert decide(planner, Scene(ego_lane=0, ego_speed_kmh=60, others=(ALONGSIDE_RIGHT,))) == ACCELERATE


@pytest.mark.parametrize("planner", [P1, P2])
def test_small_gap_ahead_in_the_right_lane_blocks_the_switch(planner):
    assert decide(planner, Scene(ego_lane=1, others=(car(2, 9.0, 60),))) == ACCELERATE  # own lane is free


@pytest.mark.parametrize("planner", [P1, P2])
def test_small_gap_ahead_in_the_own_lane_blocks_the_switch(planner):
    # the leader 9 m ahead (5 m bumper gap) is inside the following distance: brake, do not switch
    assert decide(planner, Scene(ego_lane=1, ego_speed_kmh=60, others=(car(1, 9.0, 60),))) == DECELERATE


@pytest.mark.parametrize("planner", [P1, P2])
def test_far_leader_at_the_same_speed_with_right_lane_blocked_gives_acceleration(planner):
    scene = Scene(ego_lane=0, ego_speed_kmh=60, others=(car(0, 80.0, 60), ALONGSIDE_RIGHT))
    assert decide(planner, scene) == ACCELERATE


@pytest.mark.parametrize("planner", [P1, P2])
def test_never_asks_to_switch_while_switching(planner):
    env, obs, info = start(Scene(ego_lane=0, ego_speed_kmh=60))
    p = planner(env.unwrapped.config)
    obs, _, _, _, info = env.step(SWITCH_RIGHT)
    for _ in range(8):
        assert info["switching"] and p(obs, info) == ACCELERATE  # nobody ahead: speed up while switching
        obs, _, _, _, info = env.step(NO_ACTION)


def test_p2_refuses_a_gap_p1_takes_when_the_car_behind_closes_fast():
    # 12 m behind in the right lane, 80 km/h against the ego's 50: P1's 8 m rule is satisfied.
    scene = Scene(ego_lane=0, ego_speed_kmh=50, others=(car(1, -16.0, 80),))
    assert decide(P1, scene) == SWITCH_RIGHT
    assert decide(P2, scene) == ACCELERATE


def test_p2_refuses_to_cut_in_behind_a_much_slower_car():
    scene = Scene(ego_lane=0, ego_speed_kmh=90, others=(car(1, 16.0, 30),))
    assert decide(P1, scene) == SWITCH_RIGHT
    assert decide(P2, scene) == ACCELERATE


def test_p2_takes_a_gap_when_the_car_behind_is_far_and_no_faster():
    assert decide(P2, Scene(ego_lane=0, ego_speed_kmh=60, others=(car(1, -35.0, 60),))) == SWITCH_RIGHT


def test_p2_keeps_a_larger_gap_than_p1_behind_a_slower_car():
    env, obs, info = start(Scene(ego_lane=0, ego_speed_kmh=70, others=(car(0, 40.0, 40), ALONGSIDE_RIGHT)))
    cfg = env.unwrapped.config
    from advdrive.planners import TrafficView

    view = TrafficView.from_infos(info, cfg)
    here = view.neighbours(0)
    assert (P2(cfg).wanted_gap_m(view, here) > P1(cfg).wanted_gap_m(view, here)).all()


def test_virginia_table_scaled_to_the_egos_deceleration():
    s = StoppingDistances()
    assert s.reaction_time_s == pytest.approx(1.5, abs=0.01)
    assert s.table_decel_mps2 == pytest.approx(6.9, abs=0.3)
    v60mph = 60 * 0.44704
    assert s.braking_m_at(v60mph) == pytest.approx(171 * 0.3048)
    assert s.braking_m_at(v60mph, 4.0) == pytest.approx(171 * 0.3048 * s.table_decel_mps2 / 4.0)
    assert s.braking_m_at(0.0) == 0.0  # the v^2 law below the table's first row


def test_batch_equals_per_env_calls():
    envs = gym.make_vec(advdrive.ENV_ID, num_envs=6, vectorization_mode="vector_entry_point")
    obs, infos = envs.reset(seed=4)
    for _ in range(30):
        obs, _, _, _, infos = envs.step(np.ones(6, dtype=np.int64))
    for cls in (P1, P2):
        batched = cls(envs.unwrapped.config).batch(obs, infos)
        for i in range(6):
            info_i = {k: (v[i] if not isinstance(v, dict) else {c: a[i] for c, a in v.items()})
                      for k, v in infos.items() if not k.startswith("_")}
            assert cls(envs.unwrapped.config)(obs[i], info_i) == batched[i]


def test_planners_by_name_and_a_user_defined_planner():
    assert isinstance(make_planner("p1"), P1) and isinstance(make_planner("p2"), P2)
    with pytest.raises(ValueError, match="unknown planner 'p9'"):
        make_planner("p9")

    class AlwaysBrake(Planner):
        """Brake, always."""

        name = "brake"

        def decide(self, view):
            return np.full(view.n_envs, DECELERATE)

    env, obs, info = start(Scene())
    assert AlwaysBrake()(obs, info) == DECELERATE


def test_planners_need_the_vehicle_list():
    env = gym.make(advdrive.ENV_ID, vehicle_list=False)
    obs, info = env.reset(seed=0)
    with pytest.raises(ValueError, match="vehicle_list=True"):
        P1()(obs, info)


def test_docstrings_state_the_rule_in_one_line():
    for cls in (P1, P2):
        assert cls.__doc__.startswith(f"{cls.name.upper()}: ")

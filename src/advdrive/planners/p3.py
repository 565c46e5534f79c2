"""Planner P3 (paper, sec. 4.1): risk level sets (Pierson, Schwarting, Karaman, Rus; ICRA 2018).

Every other vehicle j spreads a risk field over the road,

    H_j(q) = exp(-(d^T S_j^-1 d)^beta) / (1 + exp(-alpha * v_rel . d)),   d = q - p_j,
    S_j = diag(sigma_long^2, sigma_lat^2),
    sigma_long = length_scale * (L_j + L_ego) / 2 + speed_scale_s * |v_j - v_ego|,
    sigma_lat = width_scale * (W_j + W_ego) / 2,

where q is the ego's centre, so the ego's own footprint is folded into S_j. The logistic factor
skews the risk toward where j is going relative to the ego (a slower car ahead, a faster car
behind); at equal speeds it is 1/2. The total cost is C(q) = sum_j H_j(q) and the ego plans
inside the level set L(c) = {q : C(q) <= c}.

The plan is a graph over (lane, station) for each of a few longitudinal speed profiles
(``PROFILES``): station k is where the ego is k * ``station_steps`` steps from now under the
profile, so arrival times are known and every node is checked against the others' constant-velocity
predictions at that time. A node is kept when C <= c there and, as a hard constraint, the ego's
footprint is clear of every other footprint by ``safety_distance_m + margin_m`` and it could still
brake (at the ego's deceleration, one step late) to the speed of any vehicle ahead in that lane
without entering its safety zone. Edges run forward in a lane (one station) and diagonally one
lane right, spanning the stations the 10-step switch takes; a diagonal is kept when every step of
the switch is clear and its intermediate stations are in L(c). Edge weights are travel time, so
the first goal that the time-ordered sweep settles (Dijkstra on this DAG) is the fastest safe route
to the rightmost lane. Reaching the rightmost lane ends the episode, so routes end there; when no
route gets there within the horizon, the best is the one that gets furthest right and survives the
horizon there (earliest entry first). Profiles compete by that score; the decision is the first
edge of the winner: switch right, or the profile's first longitudinal action. With no route in
any profile, the fallback keeps speed if the next station in the current lane stays clear,
decelerates if that does, else accelerates if that does, else decelerates.

Adaptations, all documented in docs/planners.md: vehicles behind the ego that already overlap
its lane are left out (they follow the ego: the simulator's others run IDM and yield to it, and
the ego cannot move away from them except by the lane change the search looks for anyway);
a vehicle changing lane occupies its whole swept lateral span (to the next lane centre for a car,
a full lane width for a motorcycle) for the whole horizon; vehicles whose quadratic form exceeds
``risk_cutoff`` add nothing (at most exp(-cutoff^beta)).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..config import ScenarioConfig
from .base import ACCELERATE, DECELERATE, NO_ACTION, SWITCH_RIGHT, Planner, TrafficView

__all__ = ["P3", "P3Params", "PROFILES"]


@dataclass(frozen=True)
class P3Params:
    """P3's parameters; every one has a default and a range checked at construction."""

    horizon_s: float = 3.0  # planning horizon: stations reach this far ahead in time
    station_steps: int = 5  # simulator steps between stations (0.08 s): a 10-step switch spans 2
    risk_level: float = 0.3  # c: nodes need C(q) <= c
    risk_beta: float = 1.5  # exponent of the quadratic form (Pierson 2019's fit; 1 in ICRA 2018)
    risk_alpha: float = 0.8  # skew of the logistic term, in s/m^2 (Pierson 2019's fit)
    length_scale: float = 1.0  # sigma_long per half summed length
    speed_scale_s: float = 1.0  # sigma_long per m/s of |relative speed|: a time headway
    width_scale: float = 1.0  # sigma_lat per half summed width
    risk_cutoff: float = 9.0  # quadratic forms above this add no risk
    margin_m: float = 0.25  # hard constraint: the safety distance plus this, every checked step
    profile_phase_s: float = 1.0  # length of the accelerate / decelerate phase of two-phase profiles

    def __post_init__(self) -> None:
        checks = {
            "horizon_s": self.horizon_s > 0.0,
            "station_steps": isinstance(self.station_steps, int) and self.station_steps >= 1,
            "risk_level": self.risk_level > 0.0,
            "risk_beta": self.risk_beta > 0.0,
            "risk_alpha": self.risk_alpha >= 0.0,
            "length_scale": self.length_scale > 0.0,
            "speed_scale_s": self.speed_scale_s >= 0.0,
            "width_scale": self.width_scale > 0.0,
            "risk_cutoff": self.risk_cutoff > 0.0,
            "margin_m": self.margin_m >= 0.0,
            "profile_phase_s": self.profile_phase_s >= 0.0,
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"P3Params.{name} out of range: {getattr(self, name)!r}")


# Candidate longitudinal profiles, in order of preference when two score the same:
# (acceleration of phase 1 in units of the ego's accel / decel, phase-1 length in units of
# profile_phase_s (inf: the whole horizon), acceleration of phase 2).
PROFILES = (
    ("accelerate", +1.0, math.inf, 0.0),
    ("accelerate, then keep", +1.0, 1.0, 0.0),
    ("keep", 0.0, math.inf, 0.0),
    ("decelerate, then keep", -1.0, 1.0, 0.0),
    ("decelerate", -1.0, math.inf, 0.0),
)

# ---- packed layouts shared with the kernels ------------------------------------------------
# ego: float64 (N, 4)
E_LATERAL, E_LANE, E_SPEED, E_SWITCHING = range(4)
# vehicles: float64 (N, 8, M), field-major
V_PRESENT, V_DY, V_X, V_SPEED, V_VLAT, V_LENGTH, V_WIDTH, V_MOTO = range(8)
N_VFIELDS = 8
# parameters: float64 vector
(P_LANE_W, P_N_LANES, P_EGO_L, P_EGO_W, P_DT, P_ACCEL, P_DECEL, P_VMAX, P_SAFETY, P_LAT_STEP,
 P_LC_STEPS, P_STRIDE, P_STATIONS, P_MARGIN, P_BETA, P_ALPHA, P_LSCALE, P_VSCALE, P_WSCALE,
 P_LEVEL, P_CUTOFF) = range(21)
N_PARAMS = 21
# derived per-vehicle rows, float64 (9, M)
D_ACTIVE, D_DY, D_XLO, D_XHI, D_XC, D_SPEED, D_VLAT, D_HALF_L, D_SIG_LAT = range(9)

FIRST_NONE, FIRST_FORWARD, FIRST_SWITCH, FIRST_COMMITTED = -1, 0, 1, 2
INF = 1e18


class P3(Planner):
    """P3: risk level sets — Dijkstra over a lane x station graph kept inside the level set C(q) <= c of a summed
    risk field; executes the first edge."""

    name = "p3"

    def __init__(self, config: ScenarioConfig | None = None, **params):
        super().__init__(config)
        known = {f.name for f in dataclasses.fields(P3Params)}
        unknown = sorted(set(params) - known)
        if unknown:
            raise ValueError(f"unknown P3 parameter(s) {unknown}; allowed: {sorted(known)}")
        self.params = P3Params(**params)
        cfg, p = self.config, self.params
        stations = max(1, math.ceil(p.horizon_s / (p.station_steps * cfg.dt_s) - 1e-9))
        vec = np.zeros(N_PARAMS)
        vec[P_LANE_W], vec[P_N_LANES] = cfg.lane_width_m, cfg.n_lanes
        vec[P_EGO_L], vec[P_EGO_W] = cfg.car_length_m, cfg.car_width_m
        vec[P_DT], vec[P_ACCEL], vec[P_DECEL] = cfg.dt_s, cfg.accel_mps2, cfg.decel_mps2
        vec[P_VMAX], vec[P_SAFETY] = cfg.speed_limit_kmh / 3.6, cfg.safety_distance_m
        vec[P_LAT_STEP], vec[P_LC_STEPS] = cfg.lateral_speed_mps * cfg.dt_s, cfg.lane_change_steps
        vec[P_STRIDE], vec[P_STATIONS], vec[P_MARGIN] = p.station_steps, stations, p.margin_m
        vec[P_BETA], vec[P_ALPHA] = p.risk_beta, p.risk_alpha
        vec[P_LSCALE], vec[P_VSCALE], vec[P_WSCALE] = p.length_scale, p.speed_scale_s, p.width_scale
        vec[P_LEVEL], vec[P_CUTOFF] = p.risk_level, p.risk_cutoff
        self._params = vec
        phase_steps = p.profile_phase_s / cfg.dt_s
        self._profiles = np.array([
            [a1 * (cfg.accel_mps2 if a1 > 0 else cfg.decel_mps2),
             1e9 if math.isinf(n1) else round(n1 * phase_steps),
             a2 * (cfg.accel_mps2 if a2 > 0 else cfg.decel_mps2)]
            for _, a1, n1, a2 in PROFILES
        ], dtype=np.float64)

    def decide(self, view: TrafficView) -> np.ndarray:
        ego, veh = pack_view(view)
        out = np.empty(view.n_envs, dtype=np.int64)
        plan_batch(ego, veh, self._params, self._profiles, out)
        return out

    def __repr__(self) -> str:
        changed = {f.name: getattr(self.params, f.name) for f in dataclasses.fields(P3Params)
                   if getattr(self.params, f.name) != f.default}
        return f"P3({', '.join(f'{k}={v!r}' for k, v in changed.items())})"


def pack_view(view: TrafficView) -> tuple[np.ndarray, np.ndarray]:
    """The view as two contiguous float64 arrays: ego (N, 4) and vehicles (N, 8, M)."""
    n = view.n_envs
    ego = np.empty((n, 4))
    ego[:, E_LATERAL] = view.lateral_m
    ego[:, E_LANE] = view.lane
    ego[:, E_SPEED] = view.speed_mps
    ego[:, E_SWITCHING] = view.switching
    v = view.vehicles
    m = np.shape(v["dy_m"])[1] if np.ndim(v["dy_m"]) == 2 else 0
    veh = np.empty((n, N_VFIELDS, m))
    veh[:, V_PRESENT] = v["present"]
    veh[:, V_DY] = v["dy_m"]
    veh[:, V_X] = view.lateral_m[:, None] + v["dx_m"]
    veh[:, V_SPEED] = v["speed_mps"]
    veh[:, V_VLAT] = v["lateral_speed_mps"]
    veh[:, V_LENGTH] = v["length_m"]
    veh[:, V_WIDTH] = v["width_m"]
    veh[:, V_MOTO] = v["motorcycle"]
    return ego, veh


# ---- kernels -----------------------------------------------------------------------------
@njit(cache=True)
def plan_batch(ego, veh, prm, prof, out):
    """One decision per env: out[e] in {0, 1, 2, 3}."""
    for e in range(ego.shape[0]):
        out[e] = plan_one(ego[e], veh[e], prm, prof)


@njit(cache=True, inline="always")
def _clear(xe, n, s, v, d, prm, brake):
    """Hard constraint at step n with the ego's centre at lateral xe: no footprint overlapping the
    ego's laterally is within safety + margin of it; with ``brake``, the ego could also brake (one
    step late) to the speed of each such vehicle ahead without entering its safety zone."""
    half_we = 0.5 * prm[P_EGO_W]
    need = prm[P_SAFETY] + prm[P_MARGIN]
    dt, decel = prm[P_DT], prm[P_DECEL]
    t = n * dt
    for j in range(d.shape[1]):
        if d[D_ACTIVE, j] == 0.0:
            continue
        if not (xe - half_we < d[D_XHI, j] and xe + half_we > d[D_XLO, j]):
            continue
        y = d[D_DY, j] + t * d[D_SPEED, j] - s[n]
        gap = abs(y) - d[D_HALF_L, j]
        if gap < need:
            return False
        if brake and y > 0.0:
            dv = v[n] - d[D_SPEED, j]
            if dv > 0.0 and gap - dv * dt - dv * dv / (2.0 * decel) < need:
                return False
    return True


@njit(cache=True, inline="always")
def _risk(xe, n, s, v, d, prm):
    """C(q) at the ego's centre (xe, station of step n), stopping early once above the level."""
    dt = prm[P_DT]
    t = n * dt
    beta, alpha, cut, level = prm[P_BETA], prm[P_ALPHA], prm[P_CUTOFF], prm[P_LEVEL]
    lscale, vscale = prm[P_LSCALE], prm[P_VSCALE]
    ve = v[n]
    total = 0.0
    for j in range(d.shape[1]):
        if d[D_ACTIVE, j] == 0.0:
            continue
        dlat = xe - d[D_XC, j]
        q_lat = (dlat / d[D_SIG_LAT, j]) ** 2
        if q_lat > cut:
            continue
        y = d[D_DY, j] + t * d[D_SPEED, j] - s[n]  # j relative to the ego; d_long = -y
        vrel = d[D_SPEED, j] - ve
        sig_long = lscale * d[D_HALF_L, j] + vscale * abs(vrel)
        q = q_lat + (y / sig_long) ** 2
        if q > cut:
            continue
        dot = -vrel * y + d[D_VLAT, j] * dlat
        total += math.exp(-(q ** beta)) / (1.0 + math.exp(-alpha * dot))
        if total > level:
            return total
    return total


@njit(cache=True, inline="always")
def _node_ok(xe, n, s, v, d, prm):
    return _clear(xe, n, s, v, d, prm, True) and _risk(xe, n, s, v, d, prm) <= prm[P_LEVEL]


@njit(cache=True)
def _trajectory(v0, a1, n1, a2, n_steps, prm, s, v):
    """Ego displacement s[n] and speed v[n] after n steps (the simulator's semi-implicit Euler)."""
    dt, vmax = prm[P_DT], prm[P_VMAX]
    pos, speed = 0.0, v0
    s[0], v[0] = 0.0, v0
    for n in range(1, n_steps + 1):
        a = a1 if n <= n1 else a2
        speed = min(max(speed + a * dt, 0.0), vmax)
        pos += speed * dt
        s[n], v[n] = pos, speed


@njit(cache=True)
def _derive(ego, veh, prm, d):
    """Per-vehicle rows used by the checks: swept lateral spans, summed half lengths, sigma_lat;
    vehicles behind that already overlap the ego laterally are switched off (they follow it)."""
    lw, n_lanes = prm[P_LANE_W], prm[P_N_LANES]
    half_we, ego_l = 0.5 * prm[P_EGO_W], prm[P_EGO_L]
    xe = ego[E_LATERAL]
    for j in range(veh.shape[1]):
        x, w, vlat = veh[V_X, j], veh[V_WIDTH, j], veh[V_VLAT, j]
        if vlat != 0.0:
            if veh[V_MOTO, j] != 0.0:
                xt = x + lw if vlat > 0.0 else x - lw
            elif vlat > 0.0:
                xt = (math.floor(x / lw - 0.5 + 1e-9) + 1.5) * lw
            else:
                xt = (math.ceil(x / lw - 0.5 - 1e-9) - 0.5) * lw
            xt = min(max(xt, 0.5 * w), n_lanes * lw - 0.5 * w)
            lo, hi = min(x, xt) - 0.5 * w, max(x, xt) + 0.5 * w
        else:
            lo, hi = x - 0.5 * w, x + 0.5 * w
        active = veh[V_PRESENT, j] != 0.0
        follower = veh[V_DY, j] < 0.0 and abs(x - xe) < 0.5 * w + half_we
        d[D_ACTIVE, j] = 1.0 if active and not follower else 0.0
        d[D_DY, j] = veh[V_DY, j]
        d[D_XLO, j], d[D_XHI, j] = lo, hi
        d[D_XC, j] = 0.5 * (lo + hi)
        d[D_SPEED, j] = veh[V_SPEED, j]
        d[D_VLAT, j] = vlat
        d[D_HALF_L, j] = 0.5 * (veh[V_LENGTH, j] + ego_l)
        d[D_SIG_LAT, j] = prm[P_WSCALE] * 0.5 * (hi - lo + 2.0 * half_we)


@njit(cache=True)
def _committed_ok(x0, x_target, r0, s, v, d, prm):
    """The rest of a switch under way (steps 1..r0) stays clear."""
    lat = prm[P_LAT_STEP]
    sign = 1.0 if x_target >= x0 else -1.0
    dist = abs(x_target - x0)
    for n in range(1, r0 + 1):
        xe = x0 + sign * min(n * lat, dist)
        if not _clear(xe, n, s, v, d, prm, False):
            return False
    return True


@njit(cache=True)
def _search(ego, d, prm, r0, s, v, lab, first, node_memo, diag_memo):
    """Dijkstra over (lane, station) for one profile (trajectory s, v). Returns (score, first edge)."""
    lw = prm[P_LANE_W]
    n_lanes = int(prm[P_N_LANES])
    stride, K = int(prm[P_STRIDE]), int(prm[P_STATIONS])
    lcs = int(prm[P_LC_STEPS])
    span = (lcs + stride - 1) // stride  # stations a switch spans
    dt, lat = prm[P_DT], prm[P_LAT_STEP]
    level = prm[P_LEVEL]
    l0 = int(ego[E_LANE])
    switching = ego[E_SWITCHING] != 0.0
    x_target = (l0 + 0.5) * lw
    if switching:
        if not _committed_ok(ego[E_LATERAL], x_target, r0, s, v, d, prm):
            return INF, FIRST_NONE
        if l0 == n_lanes - 1:
            return r0 * dt, FIRST_COMMITTED
        if not _node_ok(x_target, r0, s, v, d, prm):
            return INF, FIRST_NONE
    elif l0 >= n_lanes - 1:
        return INF, FIRST_NONE
    lab[:, :] = INF
    first[:, :] = FIRST_NONE
    node_memo[:, :] = 0
    diag_memo[:, :] = 0
    lab[l0, 0] = r0 * dt
    first[l0, 0] = FIRST_COMMITTED if switching else FIRST_NONE
    for k in range(K + 1):
        n_k = r0 + k * stride
        for lane in range(l0, n_lanes - 1):
            if lab[lane, k] >= INF:
                continue
            here = first[lane, k]
            # diagonal: one lane right, spanning `span` stations
            if k + span <= K:
                if diag_memo[lane, k] == 0:
                    ok = True
                    x_from = (lane + 0.5) * lw
                    for i in range(1, span * stride + 1):
                        xe = x_from + min(i * lat, lw)
                        if not _clear(xe, n_k + i, s, v, d, prm, False):
                            ok = False
                            break
                        if i % stride == 0 and i < span * stride and _risk(xe, n_k + i, s, v, d, prm) > level:
                            ok = False
                            break
                    diag_memo[lane, k] = 1 if ok else 2
                if diag_memo[lane, k] == 1:
                    fe = FIRST_SWITCH if here == FIRST_NONE else here
                    if lane + 1 == n_lanes - 1:
                        if _risk((lane + 1.5) * lw, n_k + span * stride, s, v, d, prm) <= level:
                            return (n_k + lcs) * dt, fe  # the first goal settled is the earliest
                    else:
                        kk = k + span
                        if node_memo[lane + 1, kk] == 0:
                            ok2 = _node_ok((lane + 1.5) * lw, r0 + kk * stride, s, v, d, prm)
                            node_memo[lane + 1, kk] = 1 if ok2 else 2
                        entry = (r0 + kk * stride) * dt
                        if node_memo[lane + 1, kk] == 1 and (
                                entry < lab[lane + 1, kk]
                                or (entry == lab[lane + 1, kk] and fe == FIRST_SWITCH
                                    and first[lane + 1, kk] != FIRST_SWITCH)):
                            lab[lane + 1, kk] = entry
                            first[lane + 1, kk] = fe
            # forward: one station in the lane
            if k < K:
                if node_memo[lane, k + 1] == 0:
                    ok3 = _node_ok((lane + 0.5) * lw, n_k + stride, s, v, d, prm)
                    node_memo[lane, k + 1] = 1 if ok3 else 2
                if node_memo[lane, k + 1] == 1:
                    fe = FIRST_FORWARD if here == FIRST_NONE else here
                    entry = lab[lane, k]
                    if entry < lab[lane, k + 1] or (entry == lab[lane, k + 1] and fe == FIRST_SWITCH
                                                    and first[lane, k + 1] != FIRST_SWITCH):
                        lab[lane, k + 1] = entry
                        first[lane, k + 1] = fe
    # no goal within the horizon: furthest right lane survived to the end, earliest entry
    for lane in range(n_lanes - 2, l0 - 1, -1):
        if lab[lane, K] < INF:
            return 1000.0 * (n_lanes - 1 - lane) + lab[lane, K], first[lane, K]
    return INF, FIRST_NONE


@njit(cache=True)
def plan_one(ego, veh, prm, prof):
    lw = prm[P_LANE_W]
    n_lanes = int(prm[P_N_LANES])
    stride, K = int(prm[P_STRIDE]), int(prm[P_STATIONS])
    lcs = int(prm[P_LC_STEPS])
    span = (lcs + stride - 1) // stride
    lat = prm[P_LAT_STEP]
    l0 = int(ego[E_LANE])
    switching = ego[E_SWITCHING] != 0.0
    x_target = (l0 + 0.5) * lw
    r0 = int(math.ceil(abs(x_target - ego[E_LATERAL]) / lat - 1e-9)) if switching else 0
    if not switching and l0 >= n_lanes - 1:
        return NO_ACTION  # already there (the last info of a successful episode)
    d = np.empty((9, veh.shape[1]))
    _derive(ego, veh, prm, d)
    n_steps = r0 + (K + span) * stride + lcs + 1
    s = np.empty(n_steps + 1)
    v = np.empty(n_steps + 1)
    lab = np.empty((n_lanes, K + 1))
    first = np.empty((n_lanes, K + 1), dtype=np.int64)
    node_memo = np.empty((n_lanes, K + 1), dtype=np.int8)
    diag_memo = np.empty((n_lanes, K + 1), dtype=np.int8)
    best, best_first, best_p = INF, FIRST_NONE, -1
    for p in range(prof.shape[0]):
        _trajectory(ego[E_SPEED], prof[p, 0], prof[p, 1], prof[p, 2], n_steps, prm, s, v)
        score, fe = _search(ego, d, prm, r0, s, v, lab, first, node_memo, diag_memo)
        if score < best or (score == best and score < INF and fe == FIRST_SWITCH and best_first != FIRST_SWITCH):
            best, best_first, best_p = score, fe, p
    if best_p >= 0:
        if best_first == FIRST_SWITCH and not switching:
            return SWITCH_RIGHT
        a = prof[best_p, 0]
        return ACCELERATE if a > 0.0 else (DECELERATE if a < 0.0 else NO_ACTION)
    # fallback: the longitudinal action that keeps the next station in the current lane clear
    n_next = max(r0, stride)
    for a_code in (NO_ACTION, DECELERATE, ACCELERATE):
        a = 0.0 if a_code == NO_ACTION else (-prm[P_DECEL] if a_code == DECELERATE else prm[P_ACCEL])
        _trajectory(ego[E_SPEED], a, 1e9, a, n_next, prm, s, v)
        ok = True
        if switching:
            ok = _committed_ok(ego[E_LATERAL], x_target, r0, s, v, d, prm)
        if ok:
            ok = _clear(x_target, n_next, s, v, d, prm, True)
        if ok:
            return a_code
    return DECELERATE

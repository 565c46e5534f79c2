"""Simulator throughput: advdrive (batched and single env) against highway-env and EnvPool.

One run measures, on this machine, simulator steps per second, where one step is one simulator
frame *with* the observation the env returns:

* ours, batched: ``gym.make_vec(ENV_ID, num_envs=N, vectorization_mode="vector_entry_point")`` at
  several N (the best N is the headline), and the single env through ``gym.make`` (default
  wrappers); both with ``vehicle_list=False`` (training) and ``vehicle_list=True`` (planners);
* highway-env ``highway-fast-v0`` (one env) and EnvPool's C++ ``highway-fast-v0``; a policy step of
  theirs simulates ``simulation_frequency // policy_frequency`` frames (read from the env's own
  config) and returns one observation, so it counts as that many frames.

Every env gets uniformly random actions. Frames are counted only for steps that simulate: an
autoreset step (Gymnasium NEXT_STEP, ours and EnvPool's) and an explicit ``reset()`` (single envs)
are inside the timed wall clock but add no frame. Each figure is the median of several timed
repeats after a warm-up (the first call of ours compiles the numba kernels, or loads them from the
on-disk cache after the first run). The machine may be shared: a repeat during which other
processes used CPU (from /proc/stat) is run again, and the output says when one had to be kept.

It also measures what bounds our figure: the floor of writing the 2,000 B grid of one env step
with NumPy (allocate + fill an ``(N, 5, 100)`` float32 array, as every step does) and the serial
per-env-step time of the kernel on one core, split into the grid write and the IDM leader search.

Run with ``make bench`` (peers live in ``.venv-bench``); ``--quick`` for a short run,
``--skip-peers`` to measure only ours. Results go to ``benchmarks/results/sim_throughput.json``.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import gc
import json
import os
import platform
import statistics
import sys
import tempfile
import time
import warnings
from collections.abc import Callable
from importlib import metadata
from pathlib import Path

try:
    import numpy as np
except ImportError:  # run by an interpreter without the project installed
    sys.exit("error: numpy is not installed here; run `make bench` (it sets up .venv-bench) or use the "
             "interpreter of a venv where advdrive is installed")

HERE = Path(__file__).resolve().parent
DEFAULT_OUT = HERE / "results" / "sim_throughput.json"

# Targets from the issue.
TARGET_BATCHED = 1_000_000  # simulator steps/s
TARGET_VS_ENVPOOL = 5.0  # batched / EnvPool, measured in the same run
TARGET_SINGLE = 30_000  # simulator steps/s

PEER_ID = "highway-fast-v0"
GRID_BYTES = 5 * 100 * 4  # float32 occupancy grid of one env step


# ---- timing --------------------------------------------------------------------------------
class Settings:
    def __init__(self, quick: bool):
        self.quick = quick
        self.repeats = 3 if quick else 5
        self.repeat_s = 0.25 if quick else 1.0  # wall time of one timed repeat (ours, EnvPool)
        self.slow_repeat_s = 0.6 if quick else 2.0  # highway-env (tens of policy steps/s)
        self.warmup_s = 0.1 if quick else 0.3
        # Shared machine: a repeat during which other processes used >= busy_cores cores is run again
        # (up to `retries` times), after waiting up to idle_wait_s for the CPUs to be free.
        self.busy_cores = 0.15
        self.retries = 2 if quick else 4
        self.idle_wait_s = 5.0 if quick else 30.0


def _busy_jiffies() -> int | None:
    """CPU time (all cores, in clock ticks) the machine spent busy so far, from /proc/stat."""
    try:
        with open("/proc/stat") as f:
            fields = [int(x) for x in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    # user nice system idle iowait irq softirq steal ...: guest time is already inside user, and steal
    # (another VM on the host) is no process of this machine.
    return sum(fields[i] for i in (0, 1, 2, 5, 6) if i < len(fields))


def _own_cpu_s() -> float:
    t = os.times()
    return t.user + t.system


class _CpuWatch:
    """Cores' worth of CPU that *other* processes used between start() and stop() (0 = the machine
    was ours), from /proc/stat minus this process's own CPU time; None where /proc/stat is missing."""

    def start(self) -> None:
        self.busy, self.own, self.wall = _busy_jiffies(), _own_cpu_s(), time.perf_counter()

    def stop(self) -> tuple[float | None, float]:
        busy, own, wall = _busy_jiffies(), _own_cpu_s(), time.perf_counter()
        dt = max(wall - self.wall, 1e-9)
        own_cores = (own - self.own) / dt
        if busy is None or self.busy is None:
            return None, own_cores
        return max(0.0, ((busy - self.busy) / os.sysconf("SC_CLK_TCK") - (own - self.own)) / dt), own_cores


def wait_for_idle(settings: Settings) -> float:
    """Wait (at most settings.idle_wait_s) until other processes leave the CPUs alone; seconds waited."""
    t0, watch = time.perf_counter(), _CpuWatch()
    while time.perf_counter() - t0 < settings.idle_wait_s:
        watch.start()
        time.sleep(0.25)
        others, _ = watch.stop()
        if others is None or others < settings.busy_cores:
            break
    return time.perf_counter() - t0


def measure(block: Callable[[int], int], settings: Settings, repeat_s: float | None = None) -> dict:
    """Median frames/s of ``block(n_calls) -> frames`` over timed repeats of about ``repeat_s``.

    ``block`` runs ``n_calls`` env calls and returns how many simulator frames they simulated. On a
    shared machine a repeat during which other processes used CPU is discarded and run again (after
    waiting for the CPUs to be free), up to ``settings.retries`` times per repeat; one still disturbed
    then is kept and counted in ``disturbed_repeats``.
    """
    repeat_s = settings.repeat_s if repeat_s is None else repeat_s
    waited = wait_for_idle(settings)
    # Warm-up, which also calibrates the number of calls in one repeat.
    calls, t0 = 0, time.perf_counter()
    while True:
        block(1)
        calls += 1
        if time.perf_counter() - t0 >= settings.warmup_s and calls >= 3:
            break
    per_call = (time.perf_counter() - t0) / calls
    n_calls = max(3, int(repeat_s / per_call))
    rates, seconds, frames, others_per_repeat, own = [], [], [], [], []
    discarded = disturbed = 0
    watch = _CpuWatch()
    for _ in range(settings.repeats):
        for attempt in range(settings.retries + 1):
            watch.start()
            t = time.perf_counter()
            f = block(n_calls)
            dt = time.perf_counter() - t
            others, own_cores = watch.stop()
            if others is None or others < settings.busy_cores:
                break
            if attempt == settings.retries:
                disturbed += 1
                break
            discarded += 1
            waited += wait_for_idle(settings)
        rates.append(f / dt)
        seconds.append(round(dt, 4))
        frames.append(f)
        others_per_repeat.append(None if others is None else round(others, 2))
        own.append(own_cores)
    known = [o for o in others_per_repeat if o is not None]
    return {
        "steps_per_s": statistics.median(rates),
        "min_steps_per_s": min(rates),
        "max_steps_per_s": max(rates),
        "repeats": len(rates),
        "calls_per_repeat": n_calls,
        "frames_per_repeat": frames,
        "seconds_per_repeat": seconds,
        "own_cpu_cores": round(statistics.median(own), 2),
        "other_processes_cpu_cores": max(known) if known else None,
        "other_processes_cpu_cores_per_repeat": others_per_repeat,
        "discarded_repeats": discarded,
        "disturbed_repeats": disturbed,
        "waited_for_idle_s": round(waited, 2),
    }


def _wrapper_chain(env) -> str:
    names = []
    while hasattr(env, "env"):
        names.append(type(env).__name__)
        env = env.env
    return " > ".join(names) or "none"


def _random_actions(n: int, shape: tuple[int, ...], dtype, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, n, size=shape, dtype=dtype)


# ---- ours ----------------------------------------------------------------------------------
def bench_batched(n_envs: int, vehicle_list: bool, settings: Settings, copy: bool = True) -> dict:
    import gymnasium as gym

    import advdrive

    env = gym.make_vec(advdrive.ENV_ID, num_envs=n_envs, vectorization_mode="vector_entry_point",
                       vehicle_list=vehicle_list, copy=copy)
    t = time.perf_counter()
    env.reset(seed=0)
    acts = _random_actions(4, (64, n_envs), np.int64)
    _, _, term, trunc, _ = env.step(acts[0])
    first_call_s = time.perf_counter() - t
    state = {"i": 1, "pending": int(np.count_nonzero(term) + np.count_nonzero(trunc)), "calls": 0, "resets": 0}

    def block(n: int) -> int:
        i, pending, frames, resets = state["i"], state["pending"], 0, 0
        for _ in range(n):
            _, _, term, trunc, _ = env.step(acts[i & 63])
            i += 1
            frames += n_envs - pending  # envs that ended last step autoreset in this one
            resets += pending
            pending = int(np.count_nonzero(term) + np.count_nonzero(trunc))
        state["i"], state["pending"] = i, pending
        state["calls"] += n * n_envs
        state["resets"] += resets
        return frames

    res = measure(block, settings)
    env.close()
    res.update(num_envs=n_envs, vehicle_list=vehicle_list, frames_per_step=1,
               first_call_s=round(first_call_s, 3), autoreset_fraction=state["resets"] / max(state["calls"], 1))
    return res


def bench_single(vehicle_list: bool, settings: Settings) -> dict:
    import gymnasium as gym

    import advdrive

    env = gym.make(advdrive.ENV_ID, vehicle_list=vehicle_list)
    t = time.perf_counter()
    env.reset(seed=0)
    env.step(1)
    first_call_s = time.perf_counter() - t
    acts = _random_actions(4, (4096,), np.int64).tolist()
    state = {"i": 0, "episodes": 0}

    def block(n: int) -> int:
        i, episodes = state["i"], 0
        for _ in range(n):
            _, _, te, tr, _ = env.step(acts[i & 4095])
            i += 1
            if te or tr:
                env.reset()
                episodes += 1
        state["i"] = i
        state["episodes"] += episodes
        return n

    res = measure(block, settings)
    env.close()
    res.update(num_envs=1, vehicle_list=vehicle_list, frames_per_step=1, wrappers=_wrapper_chain(env),
               first_call_s=round(first_call_s, 3), mean_episode_steps=state["i"] / max(state["episodes"], 1))
    return res


# ---- peers ---------------------------------------------------------------------------------
def peer_status() -> dict[str, str | None]:
    """None per peer that imports, else why not."""
    out: dict[str, str | None] = {}
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    for name, module in (("highway-env", "highway_env"), ("envpool", "envpool")):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                __import__(module)
            out[name] = None
        except Exception as exc:  # ImportError, or a broken install
            out[name] = f"{type(exc).__name__}: {exc}"
    return out


def bench_highway_env(settings: Settings) -> dict:
    import gymnasium as gym
    import highway_env  # noqa: F401  (registers highway-fast-v0)

    env = gym.make(PEER_ID)
    cfg = env.unwrapped.config
    fps = int(cfg["simulation_frequency"] // cfg["policy_frequency"])
    env.reset(seed=0)
    env.action_space.seed(0)
    acts = _random_actions(int(env.action_space.n), (1024,), np.int64).tolist()
    state = {"i": 0}

    def block(n: int) -> int:
        i = state["i"]
        for _ in range(n):
            _, _, te, tr, _ = env.step(acts[i & 1023])
            i += 1
            if te or tr:
                env.reset()
        state["i"] = i
        return n * fps

    res = measure(block, settings, settings.slow_repeat_s)
    env.close()
    res.update(num_envs=1, frames_per_step=fps, simulation_frequency_hz=cfg["simulation_frequency"],
               policy_frequency_hz=cfg["policy_frequency"], frame_s=1.0 / cfg["simulation_frequency"],
               policy_steps_per_s=res["steps_per_s"] / fps, wrappers=_wrapper_chain(env),
               observation=cfg["observation"]["type"], vehicles_count=cfg["vehicles_count"])
    return res


def bench_envpool(num_envs: int, num_threads: int, batch_size: int | None, settings: Settings) -> dict:
    import envpool

    kwargs = {} if batch_size is None else {"batch_size": batch_size}
    env = envpool.make(PEER_ID, env_type="gymnasium", num_envs=num_envs, num_threads=num_threads, seed=0, **kwargs)
    cfg = env.spec.config
    fps = int(cfg.simulation_frequency // cfg.policy_frequency)
    n_act = int(env.action_space.n)
    acts = _random_actions(n_act, (64, batch_size or num_envs), np.int32)
    state = {"i": 0, "pending": 0, "calls": 0, "resets": 0}
    if batch_size is None:
        env.reset()

        def block(n: int) -> int:
            i, pending, frames, resets = state["i"], state["pending"], 0, 0
            for _ in range(n):
                _, _, te, tr, _ = env.step(acts[i & 63])
                i += 1
                frames += (num_envs - pending) * fps  # done envs reset in the next step
                resets += pending
                pending = int(np.count_nonzero(te | tr))
            state["i"], state["pending"] = i, pending
            state["calls"] += n * num_envs
            state["resets"] += resets
            return frames
    else:
        env.async_reset()

        def block(n: int) -> int:
            i, frames, resets = state["i"], 0, 0
            for _ in range(n):
                _, _, _, _, info = env.recv()
                # elapsed_step == 0: the env returned from a reset, not a simulated step.
                simulated = int(np.count_nonzero(info["elapsed_step"]))
                frames += simulated * fps
                resets += len(info["env_id"]) - simulated
                env.send(acts[i & 63], info["env_id"])
                i += 1
            state["i"] = i
            state["calls"] += n * batch_size
            state["resets"] += resets
            return frames

    res = measure(block, settings)
    env.close()
    frac = state["resets"] / max(state["calls"], 1)
    res.update(num_envs=num_envs, num_threads=num_threads, batch_size=batch_size or num_envs,
               mode="sync" if batch_size is None else "async", frames_per_step=fps,
               simulation_frequency_hz=int(cfg.simulation_frequency), policy_frequency_hz=int(cfg.policy_frequency),
               frame_s=1.0 / cfg.simulation_frequency, policy_steps_per_s=res["steps_per_s"] / fps,
               autoreset_fraction=frac, policy_calls_per_s=res["steps_per_s"] / fps / (1.0 - frac),
               vehicles_count=int(cfg.vehicles_count), lanes_count=int(cfg.lanes_count))
    return res


# ---- what bounds the figure ----------------------------------------------------------------
def bench_write_floor(n_envs: int, settings: Settings) -> dict:
    """NumPy floor of the grid write: per step, np.empty((N, 5, 100), float32) + fill (what the env
    allocates and writes for its observation), and a fill into a preallocated array. One thread."""
    shape = (n_envs, 5, 100)

    def alloc_fill(n: int) -> int:
        for _ in range(n):
            a = np.empty(shape, dtype=np.float32)
            a.fill(0.5)
        return n * n_envs

    buf = np.empty(shape, dtype=np.float32)

    def fill_only(n: int) -> int:
        for _ in range(n):
            buf.fill(0.5)
        return n * n_envs

    out = {"num_envs": n_envs, "bytes_per_env_step": GRID_BYTES, "threads": 1}
    for name, fn in (("alloc_fill", alloc_fill), ("fill_preallocated", fill_only)):
        r = measure(fn, settings)
        out[name] = {"env_steps_per_s": r["steps_per_s"], "gb_per_s": r["steps_per_s"] * GRID_BYTES / 1e9,
                     "ns_per_env_step": 1e9 / r["steps_per_s"]}
    return out


def bench_kernel(n_envs: int, settings: Settings) -> dict:
    """The kernel without the Gymnasium layer (``TrafficBatch.step``, no vehicle list), parallel and
    serial (one core), and the part of the serial time spent in the grid write and in the IDM leader
    search (Y sort + scan), measured by running just those kernels over the envs of a batch in the
    state random actions led it to. Frames are counted as for the env (autoreset calls add none)."""
    from numba import njit

    import advdrive
    from advdrive.sim import TrafficBatch, kernels
    from advdrive.sim.layout import ACCEL, OUT_OUTCOME

    cfg = advdrive.ScenarioConfig()
    acts = _random_actions(4, (64, n_envs), np.int64)
    seeds = np.arange(1, n_envs + 1, dtype=np.uint64) * np.uint64(0x9E3779B97F4A7C15)

    def stepper(parallel: bool):
        batch = TrafficBatch(cfg, n_envs, parallel=parallel, vehicle_list=False)
        batch.streams[:] = seeds
        batch.reset()
        for k in range(200):  # leave the start state: a mix of episodes at different steps
            res = batch.step(acts[k & 63])
        state = {"i": 200, "pending": int(np.count_nonzero(res.out[:, OUT_OUTCOME]))}

        def block(n: int) -> int:
            i, pending, frames = state["i"], state["pending"], 0
            for _ in range(n):
                res = batch.step(acts[i & 63])
                i += 1
                frames += n_envs - pending
                pending = int(np.count_nonzero(res.out[:, OUT_OUTCOME]))
            state["i"], state["pending"] = i, pending
            return frames

        return batch, block

    _, parallel_block = stepper(True)
    r_parallel = measure(parallel_block, settings)
    batch, serial_block = stepper(False)
    r_serial = measure(serial_block, settings)

    @njit(cache=False)
    def grid_only(veh, p, obs):
        for e in range(veh.shape[0]):
            kernels.observe_grid(veh, e, p, obs)

    @njit(cache=False)
    def leader_search(veh, order, p):
        for e in range(veh.shape[0]):
            kernels._sort_by_y(veh, order, e)
            kernels._idm_accelerations(veh, order, e, p)

    obs = np.empty((n_envs, *cfg.grid_shape), dtype=np.float32)
    veh, order, params = batch.vehicles, batch.order.copy(), batch.params
    grid_only(veh[:1], params, obs[:1])  # compile outside the timing
    leader_search(veh[:1], order[:1], params)
    accel = veh[:, ACCEL].copy()

    def grid(n: int) -> int:
        for _ in range(n):
            grid_only(veh, params, obs)
        return n * n_envs

    def leader(n: int) -> int:
        for _ in range(n):
            leader_search(veh, order, params)
        return n * n_envs

    r_grid, r_leader = measure(grid, settings), measure(leader, settings)
    veh[:, ACCEL] = accel
    us = {k: 1e6 / r["steps_per_s"] for k, r in (("step", r_serial), ("grid_write", r_grid),
                                                  ("leader_search", r_leader))}
    us["rest"] = us["step"] - us["grid_write"] - us["leader_search"]
    return {"num_envs": n_envs, "serial_us_per_env_step": us,
            "serial_steps_per_s": r_serial["steps_per_s"], "parallel_steps_per_s": r_parallel["steps_per_s"],
            "serial": r_serial, "parallel": r_parallel, "grid_write": r_grid, "leader_search": r_leader,
            "rest_is": "ego + adversary lane changes + motion + respawn + events + autoresets + outputs "
                       "+ allocating the step's output arrays + the Python call"}


# ---- report --------------------------------------------------------------------------------
def _fmt(x: float | None) -> str:
    return "n/a" if x is None else f"{x:,.0f}"


def _ratio(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None or b == 0 else a / b


def machine_info() -> dict:
    model = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as f:
            model = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), model)
    except OSError:
        pass
    versions = {}
    for dist in ("advdrive", "numpy", "numba", "gymnasium", "highway-env", "envpool"):
        try:
            versions[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            versions[dist] = None
    import numba

    return {"cpu": model, "cpu_count": os.cpu_count(), "numba_threads": numba.get_num_threads(),
            "python": platform.python_version(), "platform": platform.platform(), "versions": versions}


def write_json(path: Path, data: dict) -> None:
    """Atomic: a temp file in the same folder, then os.replace."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(data, f, indent=2)
            f.write("\n")
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it 0600
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="short run: fewer sizes, repeats and peer configs")
    ap.add_argument("--skip-peers", action="store_true", help="measure only advdrive (no highway-env, EnvPool)")
    ap.add_argument("--sizes", type=str, default=None, help="comma-separated num_envs of the batched env "
                    "(default 64,256,1024,4096; --quick 256,4096)")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"JSON results (default {DEFAULT_OUT})")
    args = ap.parse_args(argv)
    settings = Settings(args.quick)
    sizes = [int(s) for s in args.sizes.split(",")] if args.sizes else ([256, 4096] if args.quick
                                                                         else [64, 256, 1024, 4096])
    try:
        import advdrive
    except ImportError as exc:
        print(f"error: cannot import advdrive ({exc}); run `make bench`, or install the package "
              "(pip install -e .) into this interpreter", file=sys.stderr)
        return 2

    missing: dict[str, str] = {}
    if not args.skip_peers:
        missing = {k: v for k, v in peer_status().items() if v is not None}
        for name, why in missing.items():
            print(f"peer {name} is not available ({why}).\n  `make bench` installs the peers into .venv-bench "
                  "(pip install -e '.[bench]'); pass --skip-peers to measure only advdrive.", file=sys.stderr)

    load_start = os.getloadavg()
    started = _dt.datetime.now().astimezone()
    info = machine_info()
    print(f"advdrive simulator throughput, {started:%Y-%m-%d %H:%M %Z}, {info['cpu']}, "
          f"{info['cpu_count']} cores, numba threads {info['numba_threads']}, load avg {load_start[0]:.2f}"
          f"{' (quick)' if args.quick else ''}", flush=True)

    results: dict = {"ours": {}, "peers": {}, "floor": {}}

    disturbance = {"discarded_repeats": 0, "disturbed_repeats": 0, "max_other_cores_kept": 0.0}

    def _measurements(r: dict):
        if "calls_per_repeat" in r:
            yield r
        for v in r.values():
            if isinstance(v, dict):
                yield from _measurements(v)

    def step(label: str, fn: Callable[[], dict]) -> dict:
        print(f"  {label} ...", end=" ", flush=True)
        r = fn()
        ms = list(_measurements(r))
        rerun = sum(m["discarded_repeats"] for m in ms)
        bad = sum(m["disturbed_repeats"] for m in ms)
        worst = max((m["other_processes_cpu_cores"] or 0.0 for m in ms), default=0.0)
        disturbance["discarded_repeats"] += rerun
        disturbance["disturbed_repeats"] += bad
        disturbance["max_other_cores_kept"] = max(disturbance["max_other_cores_kept"], worst)
        notes = []
        if rerun:
            notes.append(f"{rerun} repeat(s) rerun: other processes were busy")
        if bad:
            notes.append(f"{bad} repeat(s) kept with other processes using up to {worst:.2f} cores")
        note = f"  ({'; '.join(notes)})" if notes else ""
        print(f"{_fmt(r['steps_per_s']) + ' steps/s' if 'steps_per_s' in r else 'done'}{note}", flush=True)
        return r

    # 1. ours, batched: the sizes, then the best size again with the vehicle list.
    batched = {}
    for n in sizes:
        batched[n] = step(f"batched N={n}", lambda n=n: bench_batched(n, False, settings))
    best_n = max(batched, key=lambda n: batched[n]["steps_per_s"])
    results["ours"]["batched"] = {str(n): r for n, r in batched.items()}
    results["ours"]["batched_best_num_envs"] = best_n
    results["ours"]["batched_vehicle_list"] = step(f"batched N={best_n}, vehicle_list=True",
                                                   lambda: bench_batched(best_n, True, settings))
    results["ours"]["batched_copy_false"] = step(f"batched N={best_n}, copy=False (reused output arrays)",
                                                 lambda: bench_batched(best_n, False, settings, copy=False))
    # 2. ours, single env
    results["ours"]["single"] = step("single env (gym.make)", lambda: bench_single(False, settings))
    results["ours"]["single_vehicle_list"] = step("single env, vehicle_list=True",
                                                  lambda: bench_single(True, settings))
    # 3. what bounds it
    results["floor"]["grid_write"] = {str(n): step(f"NumPy grid-write floor N={n}",
                                                   lambda n=n: bench_write_floor(n, settings)) for n in sizes}
    results["floor"]["kernel"] = step(f"kernel without the Gymnasium layer, N={best_n}",
                                      lambda: bench_kernel(best_n, settings))
    # 4. peers
    envpool_runs: list[dict] = []
    if args.skip_peers:
        results["peers"]["skipped"] = "--skip-peers"
    else:
        if "highway-env" in missing:
            results["peers"]["highway_env"] = {"skipped": missing["highway-env"]}
        else:
            results["peers"]["highway_env"] = step(f"highway-env {PEER_ID}", lambda: bench_highway_env(settings))
        if "envpool" in missing:
            results["peers"]["envpool"] = {"skipped": missing["envpool"]}
        else:
            # The reference (16 envs, 2 threads) first, then larger pools, which EnvPool prefers.
            configs = [(16, 2, None)] if args.quick else [(16, 2, None), (64, 2, None), (256, 2, None),
                                                          (256, 2, 128)]
            for ne, nt, bs in configs:
                tag = f"{'async' if bs else 'sync'} {ne} envs{f' batch {bs}' if bs else ''}, {nt} threads"
                envpool_runs.append(step(f"EnvPool {PEER_ID} {tag}",
                                         lambda a=(ne, nt, bs): bench_envpool(*a, settings)))
                gc.collect()  # the closed pool's threads go away before the next one starts
            results["peers"]["envpool"] = envpool_runs

    # ---- table ----------------------------------------------------------------------------
    ours_b = batched[best_n]["steps_per_s"]
    ours_bv = results["ours"]["batched_vehicle_list"]["steps_per_s"]
    ours_s = results["ours"]["single"]["steps_per_s"]
    ours_sv = results["ours"]["single_vehicle_list"]["steps_per_s"]
    hw = results["peers"].get("highway_env", {})
    hw_s = hw.get("steps_per_s")
    ep_ref = envpool_runs[0] if envpool_runs else None  # 16 envs, 2 threads, sync
    ep_best = max(envpool_runs, key=lambda r: r["steps_per_s"]) if envpool_runs else None

    dt = float(advdrive.ScenarioConfig().dt_s)  # our frame, s
    ms = f"{dt * 1000:.0f} ms frames"
    rows = []  # (env, sim steps/s, policy steps/s, frame length s, notes)
    for n, r in batched.items():
        rows.append((f"advdrive batched N={n}{' (best)' if n == best_n else ''}", r["steps_per_s"], None, dt,
                     f"{ms}, autoreset {100 * r['autoreset_fraction']:.1f}% of calls"))
    rows.append((f"advdrive batched N={best_n}, vehicle_list=True", ours_bv, None, dt, ms))
    ours_bc = results["ours"]["batched_copy_false"]["steps_per_s"]
    rows.append((f"advdrive batched N={best_n}, copy=False", ours_bc, None, dt, f"{ms}, output arrays reused"))
    rows.append(("advdrive single env (gym.make)", ours_s, None, dt,
                 f"{ms}, wrappers {results['ours']['single']['wrappers']}"))
    rows.append(("advdrive single env, vehicle_list=True", ours_sv, None, dt, ms))
    if hw_s is not None:
        rows.append((f"highway-env {PEER_ID} (1 env)", hw_s, hw["policy_steps_per_s"], hw["frame_s"],
                     f"{hw['frames_per_step']} frames of {hw['frame_s'] * 1000:.0f} ms per policy step"))
    for r in envpool_runs:
        tag = f"{r['num_envs']} envs{', batch ' + str(r['batch_size']) if r['mode'] == 'async' else ''}"
        rows.append((f"EnvPool {PEER_ID} {r['mode']} {tag}, {r['num_threads']} thr", r["steps_per_s"],
                     r["policy_steps_per_s"], r["frame_s"], f"{r['frames_per_step']} frames of "
                     f"{r['frame_s'] * 1000:.0f} ms per policy step, autoreset {100 * r['autoreset_fraction']:.1f}% "
                     f"of calls ({_fmt(r['policy_calls_per_s'])} calls/s)"))
    width = max(len(r[0]) for r in rows)
    print(f"\n{'env':<{width}}  {'sim steps/s':>12}  {'policy steps/s':>14}  {'driving s/s':>11}  notes")
    for name, sps, pps, frame_s, note in rows:
        print(f"{name:<{width}}  {_fmt(sps):>12}  {'' if pps is None else _fmt(pps):>14}  "
              f"{_fmt(sps * frame_s):>11}  {note}")

    def per_driving_s(a: float | None, a_frame: float, b: dict | None) -> float | None:
        return None if a is None or not b else _ratio(a * a_frame, b["steps_per_s"] * b["frame_s"])

    ratios = {
        "batched / EnvPool (16 envs, 2 threads)": _ratio(ours_b, ep_ref and ep_ref["steps_per_s"]),
        "batched / EnvPool (best config)": _ratio(ours_b, ep_best and ep_best["steps_per_s"]),
        "batched / highway-env": _ratio(ours_b, hw_s),
        "batched vehicle_list / EnvPool (16 envs, 2 threads)": _ratio(ours_bv, ep_ref and ep_ref["steps_per_s"]),
        "single / highway-env": _ratio(ours_s, hw_s),
        "single / EnvPool (16 envs, 2 threads)": _ratio(ours_s, ep_ref and ep_ref["steps_per_s"]),
        "single vehicle_list / highway-env": _ratio(ours_sv, hw_s),
        "batched / single": _ratio(ours_b, ours_s),
    }
    # The same comparisons per second of simulated driving: their frame is 200 ms, ours 16 ms.
    ratios_driving = {
        "batched / EnvPool (16 envs, 2 threads)": per_driving_s(ours_b, dt, ep_ref),
        "batched / EnvPool (best config)": per_driving_s(ours_b, dt, ep_best),
        "batched / highway-env": per_driving_s(ours_b, dt, hw or None) if hw_s is not None else None,
        "single / highway-env": per_driving_s(ours_s, dt, hw or None) if hw_s is not None else None,
    }
    print("\nratios (simulator steps/s)")
    for k, v in ratios.items():
        print(f"  {k:<52} {'n/a' if v is None else f'{v:,.1f}x'}")
    print("ratios per second of simulated driving (steps/s x frame length)")
    for k, v in ratios_driving.items():
        print(f"  {k:<52} {'n/a' if v is None else f'{v:,.2f}x'}")

    vs_ep = ratios["batched / EnvPool (16 envs, 2 threads)"]
    targets = {
        "batched >= 1,000,000 steps/s": {"value": ours_b, "ok": ours_b >= TARGET_BATCHED},
        "batched, copy=False >= 1,000,000 steps/s": {"value": ours_bc, "ok": ours_bc >= TARGET_BATCHED},
        "batched >= 5x EnvPool (same run)": {"value": vs_ep,
                                             "ok": None if vs_ep is None else vs_ep >= TARGET_VS_ENVPOOL},
        "single >= 30,000 steps/s": {"value": ours_s, "ok": ours_s >= TARGET_SINGLE},
    }
    print("\ntargets")
    for k, v in targets.items():
        ok = "n/a" if v["ok"] is None else ("met" if v["ok"] else "NOT met")
        val = "n/a" if v["value"] is None else (f"{v['value']:,.1f}x" if "EnvPool" in k else _fmt(v["value"]))
        print(f"  {k:<52} {val:>12}  {ok}")

    wf = results["floor"]["grid_write"]
    kr = results["floor"]["kernel"]
    us = kr["serial_us_per_env_step"]
    # Not a ceiling: with N envs split over the cores each core's cache holds half of the state.
    threads_x_serial = info["numba_threads"] * kr["serial_steps_per_s"]
    bounds = {
        "num_envs": best_n,
        "grid_bytes_per_env_step": GRID_BYTES,
        "write_floor_over_batched": {n: {"alloc_fill": _ratio(wf[str(n)]["alloc_fill"]["env_steps_per_s"],
                                                              batched[n]["steps_per_s"]),
                                         "fill_preallocated": _ratio(wf[str(n)]["fill_preallocated"]["env_steps_per_s"],
                                                                     batched[n]["steps_per_s"])}
                                     for n in sizes},
        "serial_us_per_env_step": us,
        "kernel_parallel_steps_per_s": kr["parallel_steps_per_s"],
        "env_over_kernel_parallel": _ratio(ours_b, kr["parallel_steps_per_s"]),
        "threads_x_serial_steps_per_s": threads_x_serial,
        "batched_over_threads_x_serial": _ratio(ours_b, threads_x_serial),
    }
    print(f"\nwhat bounds it: grid write floor ({GRID_BYTES} B per env step; NumPy, 1 thread)")
    print(f"  {'N':>6}  {'np.empty+fill':>24}  {'fill preallocated':>24}  {'floor / our batched':>20}")
    for n in sizes:
        a, f = wf[str(n)]["alloc_fill"], wf[str(n)]["fill_preallocated"]
        r = bounds["write_floor_over_batched"][n]
        print(f"  {n:>6}  {_fmt(a['env_steps_per_s']):>12} ({a['gb_per_s']:4.1f} GB/s)  "
              f"{_fmt(f['env_steps_per_s']):>12} ({f['gb_per_s']:4.1f} GB/s)  "
              f"{r['alloc_fill']:>8.1f}x / {r['fill_preallocated']:.1f}x")
    print(f"what bounds it: the kernel (N={best_n})")
    print(f"  serial on 1 core: {us['step']:.2f} us per env step = grid write {us['grid_write']:.2f} + "
          f"IDM leader search {us['leader_search']:.2f} + rest {us['rest']:.2f} (ego, adversaries, motion, respawn, "
          "events, autoresets, outputs, Python call)")
    print(f"  {info['numba_threads']} threads x serial = {_fmt(threads_x_serial)} steps/s; the batched env reaches "
          f"{100 * bounds['batched_over_threads_x_serial']:.0f}% of it; the parallel kernel without the Gymnasium "
          "layer "
          f"{_fmt(kr['parallel_steps_per_s'])} (env / kernel = {100 * bounds['env_over_kernel_parallel']:.0f}%)")

    load_end = os.getloadavg()
    if disturbance["disturbed_repeats"]:
        print(f"\nwarning: {disturbance['disturbed_repeats']} timed repeat(s) ran while other processes used up to "
              f"{disturbance['max_other_cores_kept']:.2f} of {info['cpu_count']} cores; the figures marked above "
              "are lower than on an idle machine")
    results.update(
        benchmark="sim_throughput", date=started.isoformat(timespec="seconds"), quick=args.quick,
        machine=info, load_average_start=load_start, load_average_end=load_end,
        other_processes=disturbance,
        step_definition="one simulator frame with the observation; ours: one 16 ms frame per env per step() "
                        "(autoreset steps not counted); peers: simulation_frequency // policy_frequency frames per "
                        "policy step (one observation per policy step; EnvPool autoreset steps not counted)",
        table=[{"env": n, "sim_steps_per_s": s, "policy_steps_per_s": p, "frame_s": f,
                "driving_s_per_s": s * f, "notes": t} for n, s, p, f, t in rows],
        ratios=ratios, ratios_per_driving_s=ratios_driving, targets=targets, bounds=bounds,
    )
    write_json(args.out, results)
    print(f"\nwrote {args.out}")
    if missing:
        print(f"peers not measured: {', '.join(missing)} (see above); pass --skip-peers to measure only advdrive",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

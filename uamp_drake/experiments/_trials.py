"""Monte-Carlo trial machinery: seeded reproducible starts, a pinned spawn pool, progress, failure records.

* Trial ``i`` of a campaign with seed ``s`` draws from ``numpy.random.default_rng([s, i])``: a trial's start does not
  depend on the number of trials, the number of workers or the order in which they finish.
* ``run_trials`` runs ``fn(task)`` for every task, in-process for one worker, otherwise in a ``spawn`` process pool
  with each worker pinned to its own core (``os.sched_setaffinity``; unpinned workers slowed each other down on
  this machine, DRAKE_NOTES.md). Progress goes to stderr (tqdm). A task that raises becomes a `TrialResult` with
  ``ok=False`` and the exception as its reason: failures are reported, never dropped.
* Asset files (part meshes) must exist before the pool starts: callers pass ``prepare`` or generate them first.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from tqdm import tqdm

from uamp_drake.belief import PoseBelief
from uamp_drake.experiments.calibration import Outcome
from uamp_drake.parts import export_part_models, get_part
from uamp_drake.planner import Action

_WORKER_CORE: int | None = None  # core this worker process is pinned to (None: not pinned / main process)


def trial_rng(seed: int, trial: int) -> np.random.Generator:
    """The generator of trial ``trial`` of a campaign seeded ``seed``."""
    if trial < 0:
        raise ValueError(f"trial index must be >= 0, got {trial}")
    return np.random.default_rng([int(seed), int(trial)])


@dataclass(frozen=True)
class TrialResult:
    """Outcome of one task: ``ok`` with ``value`` (the task function's return), or the ``reason`` it raised."""

    trial: int
    ok: bool
    value: Any = None
    reason: str = ""
    wall_time_s: float = 0.0
    core: int | None = None


@dataclass
class PoolInfo:
    """How a campaign ran: workers, cores used and total wall time (s)."""

    workers: int
    cores: list[int] = field(default_factory=list)
    wall_time_s: float = 0.0


def available_cores() -> list[int]:
    """Cores this process may run on."""
    return sorted(os.sched_getaffinity(0))


def _init_worker(counter, cores: Sequence[int], init: Callable | None, initargs: tuple) -> None:
    global _WORKER_CORE
    with counter.get_lock():
        index = counter.value
        counter.value += 1
    core = int(cores[index % len(cores)])
    os.sched_setaffinity(0, {core})
    _WORKER_CORE = core
    if init is not None:
        init(*initargs)


def _call(payload: tuple[Callable, int, Any]) -> TrialResult:
    fn, trial, task = payload
    t0 = time.perf_counter()
    try:
        value = fn(task)
    except Exception as err:  # noqa: BLE001 - every failure is reported with its reason
        tb = traceback.extract_tb(err.__traceback__)
        where = f" ({tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno})" if tb else ""
        return TrialResult(trial, False, None, f"{type(err).__name__}: {err}{where}",
                           time.perf_counter() - t0, _WORKER_CORE)
    return TrialResult(trial, True, value, "", time.perf_counter() - t0, _WORKER_CORE)


def _progress(total: int, desc: str, enabled: bool):
    return tqdm(total=total, desc=desc, file=sys.stderr, disable=not enabled, unit="trial", dynamic_ncols=True)


def run_trials(fn: Callable[[Any], Any], tasks: Iterable[tuple[int, Any]], *, workers: int = 1,
               desc: str = "trials", progress: bool = True, init: Callable | None = None,
               initargs: tuple = ()) -> tuple[list[TrialResult], PoolInfo]:
    """Run ``fn(task)`` for each ``(trial, task)``; results sorted by trial, one per task (failures included).

    ``fn`` and ``init`` must be module-level functions (picklable for ``spawn``). ``init(*initargs)`` runs once per
    worker (e.g. to build a Drake diagram that the worker then reuses). With ``workers == 1`` everything runs in
    this process (``init`` included). ``workers`` above the number of available cores is reduced to it.
    """
    tasks = list(tasks)
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    cores = available_cores()
    workers = min(workers, len(cores), max(len(tasks), 1))
    t0 = time.perf_counter()
    results: list[TrialResult] = []
    with _progress(len(tasks), desc, progress) as bar:
        if workers == 1:
            if init is not None:
                init(*initargs)
            for trial, task in tasks:
                results.append(_call((fn, trial, task)))
                bar.update(1)
            used = cores[:1]
        else:
            ctx = mp.get_context("spawn")
            counter = ctx.Value("i", 0)
            used = cores[:workers]
            with ctx.Pool(workers, initializer=_init_worker, initargs=(counter, used, init, initargs)) as pool:
                for res in pool.imap_unordered(_call, [(fn, trial, task) for trial, task in tasks]):
                    results.append(res)
                    bar.update(1)
                    if not res.ok:
                        bar.write(f"trial {res.trial} failed: {res.reason}", file=sys.stderr)
    results.sort(key=lambda r: r.trial)
    return results, PoolInfo(workers, list(used), time.perf_counter() - t0)


def failure_records(results: Iterable[TrialResult]) -> list[dict]:
    """``[{"trial", "reason"}]`` of the tasks that raised."""
    return [{"trial": r.trial, "reason": r.reason} for r in results if not r.ok]


# ------------------------------------------------------------------------------------------------------------
# Closed-loop execution in a worker, on top of the station's `PlanExecutor`
# ------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SimOptions:
    """Station options of a campaign: plant step (s), action-system control period (s), per-action timeout (s)."""

    time_step: float = 0.002
    control_period: float = 0.01
    timeout: float = 30.0


_EXECUTORS: dict[tuple, Any] = {}  # per process: (part, options) -> PlanExecutor


def prepare_part_assets(part_name: str) -> None:
    """Write the part's Drake model files (OBJ + SDF) before any worker starts, so workers never write them."""
    # Drake (the systems) loads here, not at the top: registering the `uamp simulate` sub-commands imports this
    # module, and their parsing and --help need no Drake
    from uamp_drake.systems.scenario import PartSpec
    from uamp_drake.systems.station import part_model_dir

    part = get_part(part_name)
    export_part_models(part, part_model_dir(part), friction=PartSpec().contact.mu)


def get_executor(part_name: str, options: SimOptions):
    """This process's `PlanExecutor` for ``part_name`` (built once; `PlanExecutor.run` resets it per trial)."""
    key = (part_name, options)
    executor = _EXECUTORS.get(key)
    if executor is None:  # Drake loads with the first executor, not at import (see prepare_part_assets)
        from uamp_drake.systems.plan_executor import PlanExecutor
        from uamp_drake.systems.scenario import PartSpec, Scenario

        scenario = Scenario(time_step=options.time_step, part=PartSpec(name=part_name))
        executor = PlanExecutor(get_part(part_name), scenario, control_period=options.control_period)
        _EXECUTORS[key] = executor
    return executor


def execute(part_name: str, options: SimOptions, actions: Sequence, initial_belief, X_WO_true: np.ndarray, *,
            seed: int = 0) -> dict:
    """Run ``actions`` from the part resting at ``X_WO_true``; picklable per-step log.

    Each step: ``kind``, ``label``, ``status``/``reason``, the true pose ``X_WO`` after it, the estimator's belief
    after it in the world (``mean_W``, ``cov_W``; the estimator applies the action model at the measured gripper
    pose), ``sim_time_s``, ``wall_time_s``.
    """
    executor = get_executor(part_name, options)
    result = executor.run(actions, initial_belief, np.asarray(X_WO_true, dtype=float), initially_grasped=False,
                          seed=seed, timeout=options.timeout)
    return {
        "X_WO_initial": result.X_WO_initial_true.tolist(),
        "steps": [{"kind": s.kind, "label": s.label, "status": s.status, "reason": s.reason,
                   "X_WO": s.X_WO_true.tolist(), "mean_W": s.belief_W.mean.tolist(), "cov_W": s.belief_W.cov.tolist(),
                   "sim_time_s": s.sim_time, "wall_time_s": s.wall_time} for s in result.steps],
        "completed": result.completed,
    }


def step_outcomes(results: Iterable[TrialResult]) -> list:
    """Calibration `Outcome` s (estimator belief after each successful step vs the true pose), all trials."""
    out = []
    for r in results:
        if not r.ok:
            continue
        for k, s in enumerate(r.value["steps"]):
            if s["status"] != "ok":
                break
            belief = PoseBelief(np.asarray(s["mean_W"]), np.asarray(s["cov_W"]), "W")
            out.append(Outcome(s["kind"], belief, np.asarray(s["X_WO"]), r.trial, k))
    return out


def timing(results: Iterable[TrialResult]) -> tuple[float, float]:
    """(simulated, wall) seconds summed over the executed steps of all trials."""
    steps = [s for r in results if r.ok for s in r.value["steps"]]
    return sum(s["sim_time_s"] for s in steps), sum(s["wall_time_s"] for s in steps)


# --- pool workers that execute one fixed action sequence from many start poses ------------------------------
_SEQUENCE_WORKER: dict = {}


def init_sequence_worker(part_name: str, actions: tuple, prior: tuple[list, list], options: SimOptions) -> None:
    """Pool initializer: the part, the action sequence ``(kind, X_WG, label)`` and the world-frame prior belief."""
    _SEQUENCE_WORKER.update(part=part_name, actions=[Action(k, np.asarray(X), label) for k, X, label in actions],
                            prior=PoseBelief(np.asarray(prior[0]), np.asarray(prior[1]), "W"), options=options)


def run_sequence_trial(task: tuple[int, list]) -> dict:
    """One start pose ``(seed, X_WO_start)``: the whole sequence closed loop (per-step true poses and beliefs)."""
    seed, X_WO_start = task
    w = _SEQUENCE_WORKER
    return execute(w["part"], w["options"], w["actions"], w["prior"], np.asarray(X_WO_start), seed=seed)

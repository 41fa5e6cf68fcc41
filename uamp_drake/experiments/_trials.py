"""Monte-Carlo trial machinery: seeded reproducible starts, a pinned spawn pool, progress, failure records.

* Trial ``i`` of a campaign with seed ``s`` draws from ``numpy.random.default_rng([s, i])``: a trial's start does not
  depend on the number of trials, the number of workers or the order in which they finish.
* ``iter_trials`` runs ``fn(task)`` for every task, in-process for one worker, otherwise in a ``spawn`` process
  pool with each worker pinned to its own core (``os.sched_setaffinity``; unpinned workers slowed each other down
  on this machine, DRAKE_NOTES.md) and single-threaded. A task that raises, or whose worker process dies, becomes a
  `TrialResult` with ``ok=False`` and the reason: failures are reported, never dropped. ``run_trials`` collects
  them under a progress bar (stderr, tqdm: trials/min and ETA).
* Asset files (part meshes) must exist before the pool starts: callers pass ``prepare`` or generate them first.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import signal
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import closing, contextmanager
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
    """How a campaign ran: workers, cores used, wall time (s) and the number of trials run (not resumed)."""

    workers: int
    cores: list[int] = field(default_factory=list)
    wall_time_s: float = 0.0
    trials_run: int = 0


def available_cores() -> list[int]:
    """Cores this process may run on."""
    return sorted(os.sched_getaffinity(0))


#: Environment of a worker: one thread each for numba, OpenMP and BLAS (the workers are the parallelism; set
#: before the worker starts, since the libraries read it when they load).
SINGLE_THREAD_ENV: dict[str, str] = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
                                     "MKL_NUM_THREADS": "1"}


@contextmanager
def _environment(values: dict[str, str]):
    """``os.environ`` updated by ``values`` inside the block (spawned children inherit it), restored after."""
    saved = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _worker_main(slot: int, core: int, inbox, outbox, init: Callable | None, initargs: tuple) -> None:
    """A pool worker pinned to ``core``: ``init`` once, then ``(fn, trial, task)`` from ``inbox`` until None."""
    global _WORKER_CORE
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the driver's: it stops the pool
    os.sched_setaffinity(0, {core})
    _WORKER_CORE = core
    try:
        if init is not None:
            init(*initargs)
    except Exception as err:  # noqa: BLE001 - reported to the driver, which stops the campaign
        outbox.put((slot, "init-error", f"{type(err).__name__}: {err}"))
        return
    outbox.put((slot, "ready", None))
    while (item := inbox.get()) is not None:
        outbox.put((slot, "result", _call(item)))


def _death_reason(process) -> str:
    code = process.exitcode
    if code is not None and code < 0:
        return f"worker process died (signal {signal.Signals(-code).name})"
    return f"worker process died (exit code {code})"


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


def progress_bar(total: int, desc: str, enabled: bool, initial: int = 0) -> tqdm:
    """The campaign's progress bar on stderr: trials done of ``total``, trials/min and ETA (see `advance`)."""
    return tqdm(total=total, initial=initial, desc=desc, file=sys.stderr, disable=not enabled, unit="trial",
                dynamic_ncols=True, postfix="- trials/min",
                bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}<{remaining}, {postfix}]")


def advance(bar: tqdm, result: TrialResult, started: float, done: int) -> None:
    """Count ``result`` on ``bar``: ``done`` trials finished in this run since ``started`` (perf_counter, s)."""
    elapsed = time.perf_counter() - started
    if elapsed > 0:
        bar.set_postfix_str(f"{60.0 * done / elapsed:.2f} trials/min", refresh=False)
    bar.update(1)
    if not result.ok:
        bar.write(f"trial {result.trial} failed: {result.reason}", file=sys.stderr)


def iter_trials(fn: Callable[[Any], Any], tasks: Sequence[tuple[int, Any]], *, workers: int = 1,
                init: Callable | None = None, initargs: tuple = ()) -> Iterator[TrialResult]:
    """``fn(task)`` for each ``(trial, task)``, yielded as each finishes (in any order), one result per task.

    With ``workers == 1`` everything runs in this process (``init`` included). Otherwise a ``spawn`` pool of
    ``workers`` processes (at most one per available core), each pinned to its own core and single-threaded
    (`SINGLE_THREAD_ENV`), runs ``init(*initargs)`` once and then one task at a time. A worker that dies mid-task
    (killed, segfault) yields that task with ``ok=False`` and the signal or exit code as its reason, and a fresh
    worker on the same core takes its place. ``init`` raising stops the pool with a `RuntimeError`.
    ``fn`` and ``init`` must be module-level functions (picklable for ``spawn``).
    """
    tasks = list(tasks)
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if not tasks:
        return
    cores = available_cores()
    workers = min(workers, len(cores), len(tasks))
    if workers == 1:
        if init is not None:
            init(*initargs)
        for trial, task in tasks:
            yield _call((fn, trial, task))
        return
    ctx = mp.get_context("spawn")
    outbox = ctx.Queue()
    procs: list = [None] * workers
    inboxes: list = [None] * workers
    busy: list[int | None] = [None] * workers  # trial each worker holds
    ready = [False] * workers

    def start(slot: int) -> None:
        inboxes[slot] = ctx.Queue()
        procs[slot] = ctx.Process(target=_worker_main, daemon=True,
                                  args=(slot, cores[slot], inboxes[slot], outbox, init, initargs))
        with _environment(SINGLE_THREAD_ENV):
            procs[slot].start()
        ready[slot], busy[slot] = False, None

    todo = list(reversed(tasks))
    try:
        for slot in range(workers):
            start(slot)
        while todo or any(b is not None for b in busy):
            for slot in range(workers):
                if ready[slot] and busy[slot] is None and todo:
                    trial, task = todo.pop()
                    busy[slot] = trial
                    inboxes[slot].put((fn, trial, task))
            try:
                slot, kind, payload = outbox.get(timeout=0.2)
            except queue.Empty:
                kind = None
            if kind is None:  # nothing finished: look for workers that died
                for slot, p in enumerate(procs):
                    if not p.is_alive() and outbox.empty():
                        if not ready[slot]:
                            raise RuntimeError(f"worker on core {cores[slot]} died while initialising: "
                                               f"{_death_reason(p)}")
                        if busy[slot] is not None:
                            yield TrialResult(busy[slot], False, None, _death_reason(p), 0.0, cores[slot])
                        start(slot)
                continue
            if kind == "init-error":
                raise RuntimeError(f"worker initialisation failed: {payload}")
            if kind == "ready":
                ready[slot] = True
            else:
                busy[slot] = None
                yield payload
    finally:
        for slot, p in enumerate(procs):
            if p is not None and p.is_alive():
                inboxes[slot].put(None)
        for p in procs:
            if p is not None:
                p.join(timeout=2)
                if p.is_alive():
                    p.terminate()


def run_trials(fn: Callable[[Any], Any], tasks: Iterable[tuple[int, Any]], *, workers: int = 1,
               desc: str = "trials", progress: bool = True, init: Callable | None = None,
               initargs: tuple = ()) -> tuple[list[TrialResult], PoolInfo]:
    """Run ``fn(task)`` for each ``(trial, task)`` (`iter_trials`); results sorted by trial, failures included.

    For campaigns that keep their results file and may run on Ray, see `uamp_drake.experiments.campaign`.
    """
    tasks = list(tasks)
    n_workers = min(max(workers, 1), len(available_cores()), max(len(tasks), 1))
    t0 = time.perf_counter()
    results: list[TrialResult] = []
    with progress_bar(len(tasks), desc, progress) as bar, \
            closing(iter_trials(fn, tasks, workers=workers, init=init, initargs=initargs)) as running:
        for res in running:
            results.append(res)
            advance(bar, res, t0, len(results))
    results.sort(key=lambda r: r.trial)
    return results, PoolInfo(n_workers, available_cores()[:n_workers], time.perf_counter() - t0, len(tasks))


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

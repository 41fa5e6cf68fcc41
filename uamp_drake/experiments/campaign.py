"""Monte-Carlo campaigns on a local pinned pool or a Ray cluster; every finished trial is kept on disk.

* Backends. ``local``: `_trials.iter_trials` (in this process for one worker, else a spawn pool pinned one worker
  per core). ``ray``: one actor per worker (one CPU each, single-threaded numba/OpenMP/BLAS) that runs
  ``init(*initargs)`` once — e.g. builds its Drake station — and then many trials. Only the trial function (by
  reference), the plain init arguments and the per-trial tasks (seeds, lists) cross the wire: pydrake diagrams and
  contexts do not pickle, and no worker opens Meshcat. Trial ``i`` depends only on its task, so the same seed
  gives the same per-trial record on either backend.
* Results file (JSON lines). A header line per campaign name (``{"campaign", "fn", "init_sha"}``), then one line
  per finished trial (``{"campaign", "trial", "task_sha", "ok", "value", "reason", "wall_time_s", "core"}``),
  appended, flushed and fsync'd as the trial completes: an interrupted campaign loses at most the trials in flight.
  Resuming (``resume=True``) skips the trials the file already holds and returns the same records as an
  uninterrupted run. A truncated last line (the writer killed mid-write) is dropped.
* A trial whose worker dies (killed, segfault) is a failed trial with that reason; the campaign goes on with a fresh
  worker. A trial that raises is a failed trial with the exception (`_trials.TrialResult`).
* One progress bar on stderr (trials/min, ETA) for either backend.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import closing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from uamp_drake.errors import UampError
from uamp_drake.experiments import _trials
from uamp_drake.experiments._trials import PoolInfo, TrialResult

BACKENDS = ("local", "ray")
FORMAT = "uamp-campaign/1"


class CampaignError(UampError, RuntimeError):
    """The campaign cannot run as asked (results file of another campaign, unknown backend, Ray missing)."""


@dataclass(frozen=True)
class CampaignOptions:
    """Where trials run and where they are kept.

    backend
        ``"local"`` or ``"ray"``.
    ray_address
        Ray cluster to join (``"auto"``, ``"HOST:6379"``, ``"ray://HOST:10001"``); None starts a local Ray instance
        unless one is already initialised in this process.
    results
        JSON-lines file the finished trials are appended to (None: not kept).
    resume
        ``results`` holds trials of an interrupted run of this campaign: skip them. Without it, a ``results`` file
        that already holds trials of the campaign is an error (nothing is overwritten).
    """

    backend: str = "local"
    ray_address: str | None = None
    results: str | None = None
    resume: bool = False

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise CampaignError(f"backend must be one of {BACKENDS}, got {self.backend!r}")
        if self.resume and self.results is None:
            raise CampaignError("resume needs the results file to resume from")
        if self.resume and not Path(self.results).is_file():
            raise CampaignError(f"cannot resume: {self.results} does not exist")


def _sha(obj: Any) -> str:
    """Digest of ``repr(obj)`` (plain data: lists, floats, ints, strings, frozen dataclasses; exact float repr)."""
    return hashlib.sha256(repr(obj).encode()).hexdigest()[:16]


def _plain(value: Any) -> Any:
    """``value`` as it reads back from JSON (lists for tuples), so fresh and resumed records are equal."""
    return json.loads(json.dumps(value))


def _fn_name(fn: Callable) -> str:
    return f"{fn.__module__}:{fn.__qualname__}"


class ResultsFile:
    """The JSON-lines record of one or more campaigns (see the module doc)."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self.headers: dict[str, dict] = {}
        self.records: dict[str, dict[int, dict]] = {}
        if self.path.is_file():
            self._read()

    def _read(self) -> None:
        good = 0  # bytes up to the last complete line
        with open(self.path, "rb") as f:
            data = f.read()
        for raw in data.splitlines(keepends=True):
            if not raw.endswith(b"\n"):
                print(f"{self.path}: dropping a truncated last line", file=sys.stderr)
                break
            good += len(raw)
            line = json.loads(raw)
            if "trial" in line:
                self.records.setdefault(line["campaign"], {})[int(line["trial"])] = line
            else:
                if line.get("format") != FORMAT:
                    raise CampaignError(f"{self.path} is not a campaign results file (format {line.get('format')})")
                self.headers[line["campaign"]] = line
        if good < len(data):
            with open(self.path, "r+b") as f:
                f.truncate(good)

    def _append(self, line: dict) -> None:
        with open(self.path, "a") as f:
            f.write(json.dumps(line) + "\n")
            f.flush()
            os.fsync(f.fileno())

    def begin(self, campaign: str, fn: Callable, initargs: tuple, *, resume: bool) -> dict[int, dict]:
        """Check or write the header of ``campaign``; the records it already holds (trial → record)."""
        header = {"format": FORMAT, "campaign": campaign, "fn": _fn_name(fn), "init_sha": _sha(initargs)}
        old = self.headers.get(campaign)
        if old is None:
            self._append(header)
            self.headers[campaign] = header
        elif not resume:
            raise CampaignError(f"{self.path} already holds campaign {campaign!r}: pass --resume {self.path} to "
                                f"continue it, or choose another results file")
        elif (old["fn"], old["init_sha"]) != (header["fn"], header["init_sha"]):
            raise CampaignError(f"cannot resume {campaign!r} from {self.path}: it was run with other settings "
                                f"(trial function or set-up differ)")
        return self.records.get(campaign, {})

    def add(self, campaign: str, task: Any, result: TrialResult) -> None:
        """Append (flushed, fsync'd) one finished trial."""
        line = {"campaign": campaign, "trial": result.trial, "task_sha": _sha(task), "ok": result.ok,
                "value": result.value, "reason": result.reason, "wall_time_s": result.wall_time_s,
                "core": result.core}
        self._append(line)
        self.records.setdefault(campaign, {})[result.trial] = line


def _record_result(line: dict) -> TrialResult:
    return TrialResult(int(line["trial"]), bool(line["ok"]), line["value"], line["reason"],
                       float(line["wall_time_s"]), line["core"])


# ---------------------------------------------------------------------------------------------------- Ray
class _TrialActor:
    """A Ray worker: ``init(*initargs)`` once (its own station), then ``fn(task)`` per trial."""

    def __init__(self, fn: Callable, init: Callable | None, initargs: tuple) -> None:
        self._fn = fn
        if init is not None:
            init(*initargs)

    def ready(self) -> int:
        return os.getpid()

    def run(self, trial: int, task: Any) -> TrialResult:
        return _trials._call((self._fn, trial, task))


def _ray_cpus(address: str | None) -> int:
    """Join (or start) Ray; the cluster's CPUs."""
    try:  # the optional extra uamp-drake[distributed]: only this backend needs Ray (and it takes seconds to load)
        import ray
    except ImportError as err:
        raise CampaignError("--backend ray needs Ray: pip install 'uamp-drake[distributed]'") from err
    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, logging_level="warning")
    return int(ray.cluster_resources().get("CPU", 1))


def _ray_trials(fn: Callable, tasks: Sequence[tuple[int, Any]], *, workers: int, init: Callable | None,
                initargs: tuple) -> Iterator[TrialResult]:
    """``fn(task)`` per task on ``workers`` Ray actors (Ray joined by `_ray_cpus`), yielded as each finishes; the
    trial of an actor that dies fails with that reason and a fresh actor takes the actor's place."""
    import ray  # loaded by _ray_cpus first, which reports a missing extra
    from ray.exceptions import RayActorError

    actor_cls = ray.remote(num_cpus=1, max_restarts=0, max_task_retries=0,
                           runtime_env={"env_vars": _trials.SINGLE_THREAD_ENV})(_TrialActor)

    def started(n: int) -> list:
        """``n`` new actors, once each has run ``init`` (`CampaignError` if one fails)."""
        actors = [actor_cls.remote(fn, init, initargs) for _ in range(n)]
        try:
            ray.get([a.ready.remote() for a in actors])
        except RayActorError as err:
            for a in actors:
                ray.kill(a)
            raise CampaignError(f"Ray worker initialisation failed: {str(err).splitlines()[0]}") from err
        return actors

    actors = started(workers)
    try:
        todo = list(reversed(tasks))
        inflight: dict = {}  # ObjectRef -> (actor slot, trial)
        idle = list(range(workers))
        while todo or inflight:
            while idle and todo:
                slot = idle.pop()
                trial, task = todo.pop()
                inflight[actors[slot].run.remote(trial, task)] = (slot, trial)
            [ref], _ = ray.wait(list(inflight), num_returns=1)
            slot, trial = inflight.pop(ref)
            try:
                result = ray.get(ref)
            except RayActorError as err:
                result = TrialResult(trial, False, None, f"Ray worker died: {str(err).splitlines()[0][:300]}")
                ray.kill(actors[slot])
                actors[slot] = started(1)[0]
            idle.append(slot)
            yield result
    finally:
        for a in actors:
            ray.kill(a)


# ---------------------------------------------------------------------------------------------------- runner
def run_campaign(name: str, fn: Callable[[Any], Any], tasks: Sequence[tuple[int, Any]], *, workers: int = 1,
                 init: Callable | None = None, initargs: tuple = (), options: CampaignOptions | None = None,
                 progress: bool = True) -> tuple[list[TrialResult], PoolInfo]:
    """Run ``fn(task)`` for each ``(trial, task)`` on ``options.backend``; one result per task, sorted by trial.

    ``name`` names the campaign in the results file and on the progress bar. ``fn`` and ``init`` are module-level
    functions; ``initargs`` and the tasks are plain data (they cross process and machine boundaries). ``init`` runs
    once per worker. Trials the resumed results file holds are not run again; their records come from the file
    (a task differing from the recorded one is a `CampaignError`). `PoolInfo` counts this run's workers and time.
    """
    options = options or CampaignOptions()
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    tasks = list(tasks)
    store = ResultsFile(options.results) if options.results is not None else None
    done: dict[int, dict] = store.begin(name, fn, initargs, resume=options.resume) if store else {}
    by_trial = dict(tasks)
    for trial, line in done.items():
        if trial in by_trial and line["task_sha"] != _sha(by_trial[trial]):
            raise CampaignError(f"cannot resume {name!r}: trial {trial} of {options.results} had another task")
    results = [_record_result(line) for trial, line in done.items() if trial in by_trial]
    todo = [(trial, task) for trial, task in tasks if trial not in done]
    if not todo:  # everything resumed: no workers
        n_workers = 0
        running = _trials.iter_trials(fn, [])
    elif options.backend == "local":
        n_workers = min(workers, len(_trials.available_cores()), len(todo))
        running = _trials.iter_trials(fn, todo, workers=n_workers, init=init, initargs=initargs)
    else:
        n_workers = min(workers, _ray_cpus(options.ray_address), len(todo))
        running = _ray_trials(fn, todo, workers=n_workers, init=init, initargs=initargs)
    t0 = time.perf_counter()
    ran = 0
    try:
        with _trials.progress_bar(len(tasks), name, progress, initial=len(results)) as bar, closing(running):
            for res in running:
                res = TrialResult(res.trial, res.ok, _plain(res.value), res.reason, res.wall_time_s, res.core)
                if store is not None:
                    store.add(name, by_trial[res.trial], res)
                results.append(res)
                ran += 1
                _trials.advance(bar, res, t0, ran)
    except KeyboardInterrupt:
        if store is not None:
            print(f"\ninterrupted: {len(results)} of {len(tasks)} trials of {name!r} are kept in {store.path}; "
                  f"continue with --resume {store.path}", file=sys.stderr)
        raise
    results.sort(key=lambda r: r.trial)
    cores = _trials.available_cores()[:n_workers] if options.backend == "local" else []
    return results, PoolInfo(n_workers, cores, time.perf_counter() - t0, ran)

"""The campaign runner: results file, resume, dead workers, and the Ray backend against the local one."""

from __future__ import annotations

import argparse
import json
import os
import signal

import pytest

from uamp_drake.actions import _parallel
from uamp_drake.experiments import bearing_plate
from uamp_drake.experiments.campaign import CampaignError, CampaignOptions, ResultsFile, run_campaign
from uamp_drake.simulations.bearing_plate import add_campaign_arguments, campaign_options

TWO_CORES = len(os.sched_getaffinity(0)) >= 2


def _square(x: int) -> dict:
    if x == 3:
        raise ValueError("three")
    return {"x": x, "sq": [x * x, x / 7]}


def _die_on_two(x: int) -> dict:
    if x == 2:
        os.kill(os.getpid(), signal.SIGKILL)
    if x == 4:
        os.kill(os.getpid(), signal.SIGSEGV)
    return _square(x)


def _simulated(value):
    """A trial's log without its wall-clock times (everything else is simulated: equal on both backends)."""
    if isinstance(value, dict):
        return {k: _simulated(v) for k, v in value.items() if k != "wall_time_s"}
    if isinstance(value, list):
        return [_simulated(v) for v in value]
    return value


def _records(results) -> list[tuple]:
    """Per-trial records without the run facts (wall time, core)."""
    return [(r.trial, r.ok, r.value, r.reason.split(" (")[0]) for r in results]


TASKS = [(i, i) for i in range(6)]


def test_results_file_keeps_every_trial_and_resume_skips_them(tmp_path, monkeypatch) -> None:
    path = tmp_path / "c.jsonl"
    full, info = run_campaign("sq", _square, TASKS, options=CampaignOptions(results=str(path)), progress=False)
    assert info.trials_run == 6
    lines = [json.loads(s) for s in path.read_text().splitlines()]
    assert lines[0]["campaign"] == "sq" and "trial" not in lines[0]
    assert sorted(line["trial"] for line in lines[1:]) == list(range(6))
    assert [r.trial for r in full if not r.ok] == [3]
    with pytest.raises(CampaignError, match="--resume"):  # never overwritten
        run_campaign("sq", _square, TASKS, options=CampaignOptions(results=str(path)), progress=False)

    # interrupted after two trials, then resumed
    part = tmp_path / "part.jsonl"
    add = ResultsFile.add

    def add_then_interrupt(self, campaign, task, result) -> None:
        add(self, campaign, task, result)
        if len(self.records[campaign]) == 2:
            raise KeyboardInterrupt  # Ctrl-C in the driver after two trials were kept

    monkeypatch.setattr(ResultsFile, "add", add_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        run_campaign("sq", _square, TASKS, options=CampaignOptions(results=str(part)), progress=False)
    monkeypatch.setattr(ResultsFile, "add", add)
    assert len(ResultsFile(part).records["sq"]) == 2
    with open(part, "a") as f:
        f.write('{"campaign": "sq", "trial": 5, "task_sh')  # killed mid-write: the truncated line is dropped
    resumed, info = run_campaign("sq", _square, TASKS, options=CampaignOptions(results=str(part), resume=True),
                                 progress=False)
    assert info.trials_run == 4
    assert _records(resumed) == _records(full)
    assert len(ResultsFile(part).records["sq"]) == 6
    again, info = run_campaign("sq", _square, TASKS, options=CampaignOptions(results=str(part), resume=True),
                               progress=False)  # nothing left to run
    assert (info.trials_run, info.workers) == (0, 0) and _records(again) == _records(full)


def test_resume_refuses_another_campaign(tmp_path) -> None:
    path = tmp_path / "c.jsonl"
    run_campaign("sq", _square, TASKS[:2], initargs=(), options=CampaignOptions(results=str(path)), progress=False)
    with pytest.raises(CampaignError, match="other settings"):
        run_campaign("sq", _die_on_two, TASKS, options=CampaignOptions(results=str(path), resume=True),
                     progress=False)
    with pytest.raises(CampaignError, match="another task"):
        run_campaign("sq", _square, [(0, 10), (1, 1)], options=CampaignOptions(results=str(path), resume=True),
                     progress=False)
    with pytest.raises(CampaignError, match="does not exist"):
        CampaignOptions(results=str(tmp_path / "none.jsonl"), resume=True)
    with pytest.raises(CampaignError, match="backend"):
        CampaignOptions(backend="dask")


@pytest.mark.skipif(not TWO_CORES, reason="needs two cores")
def test_local_pool_reports_a_killed_worker_and_finishes_the_rest(tmp_path) -> None:
    results, info = run_campaign("die", _die_on_two, TASKS, workers=2, progress=False,
                                 options=CampaignOptions(results=str(tmp_path / "d.jsonl")))
    assert [r.trial for r in results] == list(range(6))
    reasons = {r.trial: r.reason for r in results if not r.ok}
    assert set(reasons) == {2, 3, 4}
    assert "SIGKILL" in reasons[2] and "SIGSEGV" in reasons[4] and "ValueError: three" in reasons[3]
    assert [r.value["sq"][0] for r in results if r.ok] == [0, 1, 25]
    assert info.workers == 2


@pytest.fixture(scope="module")
def ray_instance():
    """A local Ray instance of two CPUs whose workers can import this module (for its trial functions)."""
    ray = pytest.importorskip("ray")
    # compiled before Ray starts: under pytest (not in `uamp`), numba fails to type numba.get_num_threads() in
    # compiled code once Ray is initialised ("Untyped global name 'print'"); the planner's kernels call it
    _parallel._num_threads()
    saved = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (os.path.dirname(__file__), saved) if p)
    try:
        ray.init(num_cpus=2, include_dashboard=False, logging_level="error")
    finally:
        if saved is None:
            os.environ.pop("PYTHONPATH")
        else:
            os.environ["PYTHONPATH"] = saved
    yield ray
    ray.shutdown()


def test_ray_reports_a_killed_worker_and_finishes_the_rest(ray_instance) -> None:
    results, info = run_campaign("die", _die_on_two, TASKS, workers=2, progress=False,
                                 options=CampaignOptions(backend="ray"))
    assert [r.trial for r in results] == list(range(6))
    reasons = {r.trial: r.reason for r in results if not r.ok}
    assert set(reasons) == {2, 3, 4}
    assert all("Ray worker died" in reasons[t] for t in (2, 4)) and "ValueError: three" in reasons[3]
    assert [r.value["sq"][0] for r in results if r.ok] == [0, 1, 25]
    assert info.workers == 2


def test_ray_campaign_of_four_bearing_plate_trials_equals_the_local_one(ray_instance, tmp_path) -> None:
    kw = {"trials": 4, "seed": 3, "workers": 2, "method": "paper", "progress": False}
    local = bearing_plate.run(**kw, campaign=CampaignOptions(results=str(tmp_path / "local.jsonl")))
    remote = bearing_plate.run(**kw, campaign=CampaignOptions(backend="ray", results=str(tmp_path / "ray.jsonl")))
    assert remote["backend"] == "ray" and local["backend"] == "local"
    per_trial = [{t: (r["ok"], _simulated(r["value"]), r["reason"])
                  for t, r in ResultsFile(tmp_path / f).records["bearing-plate"].items()}
                 for f in ("local.jsonl", "ray.jsonl")]
    assert sorted(per_trial[0]) == [0, 1, 2, 3]
    assert per_trial[0] == per_trial[1]
    assert all(ok and value["completed"] for ok, value, _ in per_trial[0].values())
    for key in ("success_rate", "control_success_rate", "hole_offsets_mm", "failures", "calibration"):
        assert local[key] == remote[key], key


def test_cli_campaign_options(tmp_path) -> None:
    parser = argparse.ArgumentParser()
    add_campaign_arguments(parser, trials=4)
    opts = campaign_options(parser.parse_args(["--json", str(tmp_path / "r.json")]))
    assert opts == CampaignOptions("local", None, str(tmp_path / "r.trials.jsonl"), resume=False)
    (tmp_path / "r.trials.jsonl").write_text("")
    opts = campaign_options(parser.parse_args(["--backend", "ray", "--ray-address", "auto",
                                               "--resume", str(tmp_path / "r.trials.jsonl")]))
    assert (opts.backend, opts.ray_address, opts.resume) == ("ray", "auto", True)
    with pytest.raises(CampaignError, match="--backend ray"):
        campaign_options(parser.parse_args(["--ray-address", "auto"]))
    with pytest.raises(CampaignError, match="same file"):
        campaign_options(parser.parse_args(["--results", "a.jsonl", "--resume", str(tmp_path / "r.trials.jsonl")]))
    assert campaign_options(parser.parse_args([])).results is None

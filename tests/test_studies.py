"""Studies at scale: a results file that resumes (and survives a torn last line), a
real Dask LocalCluster giving the process pool's rows, and Ctrl-C to a real
`polypod experiment` process: exit 130, finished trials kept, no process left."""
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from polypod.cli import main

SWEEP = ["experiment", "av-sweep", "--sim", "kinematic", "--legs", "8", "--trials", "2", "--cycles", "1", "--json"]
N_TRIALS = 3 * 6 * 2     # terrains x A_v x trials


def rows(capsys, *argv, err=None):
    assert main(list(argv)) == 0
    cap = capsys.readouterr()
    if err is not None:
        err.append(cap.err)
    return json.loads(cap.out)["rows"]


def keys(path):
    """The trial keys of a results file (its first line says what the file is)."""
    first, *records = path.read_text().splitlines()
    assert "polypod trial results" in json.loads(first)["file"]
    return [json.loads(line)["key"] for line in records]


@pytest.fixture(scope="module")
def uninterrupted():
    out = subprocess.run([sys.executable, "-m", "polypod", *SWEEP, "--quiet"], capture_output=True, text=True,
                         check=True).stdout
    return json.loads(out)["rows"]


@pytest.mark.slow
def test_a_rerun_runs_only_missing_trials_and_drops_a_torn_line(tmp_path, capsys, uninterrupted):
    res = tmp_path / "r.jsonl"
    first = rows(capsys, *SWEEP, "--results", str(res), "--quiet")
    assert first == uninterrupted                     # the file changes nothing
    ks = keys(res)
    assert len(ks) == len(set(ks)) == N_TRIALS
    text = res.read_text()
    res.write_text(text[:-40])                        # the last record cut off while being written
    err = []
    again = rows(capsys, *SWEEP, "--results", str(res), "--workers", "1", err=err)
    err = err[0]
    assert "dropped a torn last line" in err and f"{N_TRIALS - 1} of {N_TRIALS} trials already in" in err
    assert again == first and res.read_text() == text  # the one lost trial ran again, nothing else did


def test_a_results_file_that_is_not_one_is_refused(tmp_path, capsys):
    bad = tmp_path / "r.jsonl"
    bad.write_text("hello\n{}\n")
    assert main([*SWEEP, "--results", str(bad)]) == 2
    assert "not a polypod results file" in capsys.readouterr().err
    assert bad.read_text() == "hello\n{}\n"


def _group_members(pgid: int) -> list[int]:
    found = []
    for d in os.listdir("/proc"):
        try:
            fields = open(f"/proc/{d}/stat").read().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            found.append(int(d))
    return found


@pytest.mark.slow
@pytest.mark.parametrize("to", ["parent", "group twice"])
def test_sigint_keeps_finished_trials_and_the_rerun_completes(tmp_path, capsys, cli_env, to, uninterrupted):
    res = tmp_path / "r.jsonl"
    p = subprocess.Popen([sys.executable, "-m", "polypod", *SWEEP, "--results", str(res), "--workers", "2"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=cli_env, start_new_session=True)
    for _ in range(600):
        if res.exists() and res.read_text().count("\n") >= 1 + 3:      # the first line and 3 trials
            break
        time.sleep(0.05)
    workers = _group_members(p.pid)
    assert len(workers) >= 3                          # the parent and its pool
    if to == "parent":
        os.kill(p.pid, signal.SIGINT)
    else:
        os.killpg(p.pid, signal.SIGINT)
        time.sleep(0.05)
        os.killpg(p.pid, signal.SIGINT)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 130 and out == ""
    kept = len(keys(res))
    assert 3 <= kept < N_TRIALS
    assert f"interrupted, {kept} of {N_TRIALS} trials finished, kept in {res}" in err
    assert "Traceback" not in err
    for _ in range(100):                              # the pool is gone (not orphaned)
        if not _group_members(p.pid):
            break
        time.sleep(0.05)
    assert _group_members(p.pid) == []
    if to == "parent":
        assert rows(capsys, *SWEEP, "--results", str(res), "--quiet") == uninterrupted
        ks = keys(res)
        assert len(ks) == len(set(ks)) == N_TRIALS     # no trial ran twice


@pytest.mark.slow
def test_a_dask_local_cluster_gives_the_pools_rows_bit_for_bit(capsys, uninterrupted):
    from distributed import LocalCluster

    from polypod.lab.runner import run_trials
    from polypod.lab.trials import Trial, run_trial
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster:
        addr = cluster.scheduler_address
        assert rows(capsys, *SWEEP, "--scheduler", addr, "--quiet") == uninterrupted
        physics = [Trial("centipede8", "rugose:0.32", 3, 1, "open:20", sim="physics")]
        assert run_trials(physics, scheduler=addr, progress=False) == [run_trial(physics[0])]


def test_executor_options_are_checked(capsys):
    assert main([*SWEEP, "--workers", "0"]) == 2               # refused at parse time: one line, exit 2
    assert "--workers: 0 is out of range; give from 1 to 1024" in capsys.readouterr().err
    assert main([*SWEEP, "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"]) == 2
    assert "not both" in capsys.readouterr().err


@pytest.mark.slow
def test_a_dask_worker_killed_mid_study_loses_nothing_and_counts_nothing_twice(tmp_path):
    import threading

    from distributed import Client, LocalCluster

    from polypod.lab.runner import run_trials
    from polypod.lab.trials import Trial, run_trial
    trials = [Trial("centipede8", "rugose:0.32", seed, 1, "open:20") for seed in range(8)]
    res = tmp_path / "r.jsonl"
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster:
        # the workers' PIDs, by a client closed before the runner's own connects: two clients
        # in one process share distributed's loop machinery, which raced on a loaded machine
        # (an asyncio Event bound to another loop)
        with Client(cluster) as client:
            pids = list(client.run(os.getpid).values())
        killed = []

        def kill_one_when_two_are_done():
            for _ in range(1200):
                if res.exists() and res.read_text().count("\n") >= 1 + 2:
                    os.kill(pids[0], signal.SIGKILL)
                    killed.append(pids[0])
                    return
                time.sleep(0.01)
        killer = threading.Thread(target=kill_one_when_two_are_done)
        killer.start()
        got = run_trials(trials, scheduler=cluster.scheduler_address, results=res, progress=False)
        killer.join()
    assert killed                                     # a worker died while trials were left
    assert got == [run_trial(t) for t in trials]
    ks = keys(res)
    assert len(ks) == len(set(ks)) == len(trials)

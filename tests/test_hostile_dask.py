"""`--scheduler` against what is not a working Dask scheduler (issue 19, item 6): a port
that accepts and never answers, one that answers other bytes, a scheduler without
workers and an address of another protocol each end in one line naming the option,
within the time given. Real sockets on 127.0.0.1; each wait is a second or two."""
import socket
import threading
import time

import pytest

from polypod.cli import main
from polypod.lab import runner
from polypod.lab.trials import Trial

SWEEP = ["experiment", "av-sweep", "--sim", "kinematic", "--legs", "8", "--trials", "1", "--cycles", "0.5", "--quiet"]


class Listener:
    """A TCP port on 127.0.0.1 that accepts every connection and then either says nothing
    or sends `junk` (and keeps the connection open)."""

    def __init__(self, junk: bytes = b""):
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.address = f"tcp://127.0.0.1:{self.sock.getsockname()[1]}"
        self.junk, self.conns, self.accepted = junk, [], threading.Event()
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self):
        while True:
            try:
                c, _ = self.sock.accept()
            except OSError:
                return
            self.conns.append(c)
            self.accepted.set()
            if self.junk:
                c.sendall(self.junk)

    def close(self):
        self.sock.close()
        for c in self.conns:
            c.close()


@pytest.fixture
def short_waits(monkeypatch):
    monkeypatch.setattr(runner, "CONNECT_TIMEOUT_S", 1.0)
    monkeypatch.setattr(runner, "NO_WORKERS_TIMEOUT_S", 1.5)


def refused_within(capsys, argv, seconds, *words):
    t0 = time.monotonic()
    assert main(argv) == 2
    took = time.monotonic() - t0
    err = capsys.readouterr().err
    assert err.startswith("polypod: error: --scheduler ") and err.count("\n") == 1, err
    for w in words:
        assert w in err, err
    assert took < seconds, took
    return err


@pytest.mark.slow
@pytest.mark.parametrize("junk,hint", [
    (b"", "accepts connections but said nothing in 1 s"),
    (b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n", "not a Dask scheduler"),
    (b"\x05\x00\x00\x00\x00\x00\x00\x00hello", "not a Dask scheduler"),      # a small length, then not frames
])
def test_a_port_that_is_not_a_dask_scheduler_is_one_line(capsys, short_waits, junk, hint):
    port = Listener(junk)
    try:
        refused_within(capsys, [*SWEEP, "--scheduler", port.address], 20, port.address, hint)
        assert port.accepted.is_set()                    # it did connect: the refusal is about the answer
    finally:
        port.close()


@pytest.mark.slow
def test_a_port_nobody_listens_on_is_one_line(capsys, short_waits):
    s = socket.create_server(("127.0.0.1", 0))
    address = f"tcp://127.0.0.1:{s.getsockname()[1]}"
    s.close()
    refused_within(capsys, [*SWEEP, "--scheduler", address], 20, address, "cannot connect")


@pytest.mark.slow
def test_a_scheduler_without_workers_is_one_line(tmp_path, short_waits):
    from distributed import LocalCluster
    res = tmp_path / "r.jsonl"
    trials = [Trial("centipede8", "flat", 0, 0.5, "open:0")]
    with LocalCluster(n_workers=0, processes=False, protocol="tcp://", host="127.0.0.1",
                      dashboard_address=":0") as cluster:
        t0 = time.monotonic()
        with pytest.raises(ValueError) as e:
            runner.run_trials(trials, scheduler=cluster.scheduler_address, results=res, progress=False)
        took = time.monotonic() - t0
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"--scheduler {cluster.scheduler_address}: ")
    assert "no worker joined in 1.5 s" in msg and "dask worker" in msg
    assert took < 20


@pytest.mark.slow
def test_every_worker_leaving_mid_study_is_one_line_and_keeps_the_finished(tmp_path, short_waits, monkeypatch):
    import re
    import subprocess
    import sys

    from distributed import Client, LocalCluster
    monkeypatch.setattr(runner, "WORKERS_CHECK_S", 0.2)
    res = tmp_path / "r.jsonl"
    trials = [Trial("centipede8", "flat", seed, 0.5, "open:0") for seed in range(40)]
    with LocalCluster(n_workers=0, processes=False, protocol="tcp://", host="127.0.0.1",
                      dashboard_address=":0") as cluster:
        address = cluster.scheduler_address
        # no nanny: a killed worker stays dead, as a machine that went away does
        worker = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address, "--no-nanny",
                                   "--nthreads", "1"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            with Client(address) as client:
                client.wait_for_workers(1, timeout=120)

            def kill_when_two_are_done():
                for _ in range(12000):
                    if res.exists() and res.read_text().count("\n") >= 1 + 2:
                        break
                    time.sleep(0.01)
                worker.kill()
            killer = threading.Thread(target=kill_when_two_are_done)
            killer.start()
            t0 = time.monotonic()
            with pytest.raises(runner.WorkersLeft) as e:
                runner.run_trials(trials, scheduler=address, results=res, progress=False)
            took = time.monotonic() - t0
            killer.join()
        finally:
            worker.kill()
            worker.wait()
    msg = str(e.value)
    m = re.fullmatch(rf"--scheduler {address}: every worker left, and none joined in 1.5 s, with (\d+) of 40 "
                     rf"trials unfinished; start workers \(`dask worker {address}`\); (\d+) of 40 trials finished, "
                     rf"kept in {res}; rerun with --results {res} to run the other (\d+)", msg)
    assert m, msg
    unfinished, finished, other = map(int, m.groups())
    assert finished >= 2 and unfinished + finished == 40 and other == unfinished
    assert res.read_text().count("\n") == 1 + finished           # the header, then each finished trial
    assert took < 60


@pytest.mark.parametrize("address", ["ucx://127.0.0.1:8786", "tls://127.0.0.1:8786", "inproc://x",
                                     "tcp://127.0.0.1", "tcp://127.0.0.1:99999", "tcp://:8786", "127.0.0.1:x"])
def test_an_address_of_another_kind_is_one_line(capsys, address):
    refused_within(capsys, [*SWEEP, "--scheduler", address], 10, address, "tcp://HOST:PORT")

"""Who may watch a run through `polypod live` (hostile input 4 and 5): on loopback only a
process of the operator's user (or root), as the run's own socket allows; from a browser
only the Foxglove app's origin. Real processes and real sockets: a connection from
another user is made by a child process that has become `nobody` (as root, which CI is)."""
import os
import socket
import subprocess
import sys
import time

import pytest

from polypod.live_gate import origin_refusal, tcp_owner


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_origins():
    assert origin_refusal(None) == ""                                  # the desktop app, a script
    assert origin_refusal("https://app.foxglove.dev") == ""
    why = origin_refusal("https://evil.example")
    assert "origin 'https://evil.example' may not watch the run" in why


def test_the_kernel_names_the_user_of_a_loopback_connection():
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen()
    client = socket.create_connection(server.getsockname())
    try:
        assert tcp_owner(client.getsockname()[1], server.getsockname()[1]) == os.getuid()
        assert tcp_owner(client.getsockname()[1], server.getsockname()[1] + 1) is None
    finally:
        client.close()
        server.close()


def _as_nobody():
    os.setgid(65534)
    os.setuid(65534)


def _start(cli_env, *argv):
    proc = subprocess.Popen([sys.executable, "-m", "polypod", "live", *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=cli_env)
    first = proc.stdout.readline()
    assert first.startswith("polypod live: "), first + (proc.stdout.read() if proc.poll() is not None else "")
    return proc


def _request(port: int, head: str, as_nobody: bool = False) -> str:
    """Send one HTTP request head to 127.0.0.1:port from a child (`nobody` if asked); its answer."""
    code = ("import socket,sys\ns=socket.create_connection(('127.0.0.1', int(sys.argv[1])), timeout=20)\n"
            "s.sendall(sys.argv[2].encode())\nout=b''\n"
            "while True:\n    d=s.recv(65536)\n    out+=d\n    if not d or b'\\r\\n\\r\\n' in out: break\n"
            "sys.stdout.write(out.decode('latin-1'))\n")
    # the child needs the standard library only: a Python `nobody` may run (not one in root's home)
    python = next((p for p in ("/usr/bin/python3", "/usr/local/bin/python3") if os.access(p, os.X_OK)), sys.executable)
    done = subprocess.run([python, "-c", code, str(port), head], capture_output=True, text=True, timeout=60,
                          preexec_fn=_as_nobody if as_nobody else None, cwd="/")
    return done.stdout + done.stderr


@pytest.mark.slow
def test_foxglove_refuses_a_web_pages_origin_and_another_user(tmp_path, cli_env):
    port = free_port()
    folder = tmp_path / "live"
    folder.mkdir(mode=0o700)
    live = _start(cli_env, "--foxglove", "--foxglove-port", str(port), "--from", str(folder / "live.sock"))
    try:
        upgrade = (f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                   "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n"
                   "Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n")
        evil = _request(port, upgrade + "Origin: https://evil.example\r\n\r\n")
        assert evil.startswith("HTTP/1.1 403") and "may not watch the run" in evil, evil
        app = _request(port, upgrade + "Origin: https://app.foxglove.dev\r\n\r\n")
        assert app.startswith("HTTP/1.1 101"), app                          # the Foxglove web app: served
        if os.geteuid() == 0:
            other = _request(port, upgrade + "\r\n", as_nobody=True)
            assert other.startswith("HTTP/1.1 403") and "user ID 65534, not from you or root" in other, other
    finally:
        live.terminate()
        out = live.communicate(timeout=30)[0]
    assert "refused a Foxglove client: origin 'https://evil.example'" in out


@pytest.mark.slow
def test_the_page_on_loopback_refuses_another_local_user(tmp_path, cli_env):
    if os.geteuid() != 0:
        pytest.fail("this test needs root, to make the other user's process (CI runs as root)")
    port = free_port()
    folder = tmp_path / "live"
    folder.mkdir(mode=0o700)
    live = _start(cli_env, "--port", str(port), "--from", str(folder / "live.sock"))
    try:
        head = f"GET /events HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nConnection: close\r\n\r\n"
        t_end = time.monotonic() + 30
        while "HTTP/1.1" not in (mine := _request(port, head)) and time.monotonic() < t_end:
            time.sleep(0.2)
        assert mine.startswith("HTTP/1.1 200"), mine                          # the operator: the stream
        other = _request(port, head, as_nobody=True)
        assert other.startswith("HTTP/1.1 403") and "user ID 65534, not from you or root" in other, other
    finally:
        live.terminate()
        live.communicate(timeout=30)

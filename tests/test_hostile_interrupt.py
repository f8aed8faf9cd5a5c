"""Ctrl-C while the `polypod` command is still starting (issue 19, item 14): a real
`polypod` process (the installed entry point) and a real SIGINT, delivered while the
command line is being imported, end as `polypod: interrupted`, exit 130, no traceback.

The signal is timed by the child itself: a `sitecustomize` on its PYTHONPATH adds an
import hook that sends SIGINT to its own process when `polypod.cli` (or a module the
command imports) is about to be imported, so the interrupt lands there on any machine,
loaded or idle."""
import os
import shutil
import signal
import subprocess
import sys
import textwrap

import pytest

HOOK = textwrap.dedent("""
    import os, signal, sys

    class InterruptOnImport:
        def find_spec(self, name, path=None, target=None):
            if name == os.environ["INTERRUPT_ON_IMPORT"]:
                sys.meta_path.remove(self)
                os.kill(os.getpid(), signal.SIGINT)
            return None

    sys.meta_path.insert(0, InterruptOnImport())
""")


def entry_point() -> str:
    found = shutil.which("polypod", path=os.path.dirname(sys.executable))
    if found is None:
        pytest.skip("no polypod entry point beside this interpreter")
    return found


@pytest.mark.slow
@pytest.mark.parametrize("module", ["polypod.cli", "polypod.cli.board", "polypod.boards", "argparse"])
def test_ctrl_c_during_the_entry_points_imports_is_one_line_and_130(tmp_path, cli_env, module):
    (tmp_path / "sitecustomize.py").write_text(HOOK)
    env = dict(cli_env, PYTHONPATH=os.pathsep.join([str(tmp_path), *filter(None, [cli_env.get("PYTHONPATH")])]),
               INTERRUPT_ON_IMPORT=module)
    p = subprocess.run([entry_point(), "board", "list"], capture_output=True, text=True, env=env, timeout=120)
    assert "Traceback" not in p.stderr and "KeyboardInterrupt" not in p.stderr, p.stderr
    assert p.returncode == 130, (p.returncode, p.stderr)
    assert p.stderr.strip() == "polypod: interrupted" and p.stdout == ""


@pytest.mark.slow
def test_an_ignored_sigint_stays_ignored(tmp_path, cli_env):
    """A command started with SIGINT ignored (nohup, a background job of a script) is not
    made interruptible by the start-up guard: it runs to its end."""
    (tmp_path / "sitecustomize.py").write_text(HOOK)
    env = dict(cli_env, PYTHONPATH=str(tmp_path), INTERRUPT_ON_IMPORT="polypod.cli")
    p = subprocess.run([entry_point(), "board", "list"], capture_output=True, text=True, env=env, timeout=120,
                       preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    assert p.returncode == 0 and "centipede12" in p.stdout, p.stderr

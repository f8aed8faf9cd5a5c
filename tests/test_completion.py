"""`polypod completion`: the script completes in a real bash (its completion function
called as bash-completion calls it) and loads in a real zsh through bashcompinit;
`--install` writes it where each shell looks."""
import os
import subprocess
import sys

import pytest

from polypod.cli import main


def completions(shell_script: str, *words: str) -> list[str]:
    """What bash offers for the command line `words` (the last one being completed)."""
    calls = " ".join(f"'{w}'" for w in words)
    out = subprocess.run(["bash", "-c", f'source "$1"; COMP_WORDS=({calls}); COMP_CWORD={len(words) - 1}; '
                                        'COMPREPLY=(); _polypod; printf "%s\\n" "${COMPREPLY[@]}"', "bash",
                          shell_script], capture_output=True, text=True, timeout=60, check=True)
    return [line for line in out.stdout.splitlines() if line]


@pytest.fixture(scope="module")
def bash_script(tmp_path_factory):
    path = tmp_path_factory.mktemp("completion") / "polypod.bash"
    out = subprocess.run([sys.executable, "-m", "polypod", "completion", "bash"], capture_output=True, text=True,
                         timeout=60, check=True)
    path.write_text(out.stdout)
    return str(path)


def test_bash_completes_commands_verbs_options_and_choices(bash_script, tmp_path):
    assert completions(bash_script, "polypod", "se") == ["service", "servo"]
    assert completions(bash_script, "polypod", "servo", "i") == ["info"]
    assert completions(bash_script, "polypod", "servo", "info", "--j") == ["--json"]
    assert completions(bash_script, "polypod", "run", "--sim", "") == ["kinematic", "physics"]
    assert completions(bash_script, "polypod", "record", "export", "--r") == ["--ros2"]
    assert completions(bash_script, "polypod", "run", "--log-level", "w") == ["warning"]
    assert "--force" in completions(bash_script, "polypod", "run", "--f")
    mine = tmp_path / "walk.mcap"
    mine.write_bytes(b"")
    assert completions(bash_script, "polypod", "run", "--record", str(tmp_path / "wa")) == [str(mine)]   # a path
    assert completions(bash_script, "polypod", "record", "recover", str(tmp_path / "w")) == [str(mine)]


def test_zsh_loads_it_through_bashcompinit():
    script = subprocess.run([sys.executable, "-m", "polypod", "completion", "zsh"], capture_output=True, text=True,
                            timeout=60, check=True).stdout
    assert script.startswith("#compdef polypod\n")
    # zsh filters the words itself (its compgen offers them all): the command path and the option value
    probe = ('autoload -U +X compinit && compinit -u -d "$TMPDIR/zcompdump"; eval "$(cat)"; '
             'print -r -- "${_comps[polypod]}"; '
             "emulate sh -c 'COMP_WORDS=(polypod run --sim x); COMP_CWORD=3; _polypod; echo \"${COMPREPLY[*]}\"'; "
             "emulate sh -c 'COMP_WORDS=(polypod servo info x); COMP_CWORD=3; _polypod; echo \"${COMPREPLY[*]}\"'")
    out = subprocess.run(["zsh", "-f", "-c", probe], input=script, capture_output=True, text=True, timeout=60,
                         env={**os.environ, "TMPDIR": os.environ.get("TMPDIR", "/tmp")})
    assert out.returncode == 0, out.stderr
    registered, sims, info = out.stdout.splitlines()
    assert registered == "_bash_complete -o filenames -F _polypod"
    assert sims == "kinematic physics"
    assert "--json" in info.split() and "ping" not in info.split()


@pytest.mark.parametrize("shell, where", [("bash", ".local/share/bash-completion/completions/polypod"),
                                          ("zsh", ".zfunc/_polypod")])
def test_install_writes_it_where_the_shell_looks(tmp_path, monkeypatch, capsys, shell, where):
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.delenv("XDG_DATA_HOME", raising=False)
    assert main(["completion", shell, "--install"]) == 0
    assert (tmp_path / where).read_text().count("complete -o filenames -F _polypod polypod") == 1
    if shell == "zsh":
        rc = (tmp_path / ".zshrc").read_text()
        assert "fpath=(~/.zfunc $fpath)" in rc and "compinit" in rc
        assert main(["completion", shell, "--install"]) == 0          # again: the lines are not added twice
        assert (tmp_path / ".zshrc").read_text() == rc
    assert "open a new shell" in capsys.readouterr().out

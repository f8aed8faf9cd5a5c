"""`polypod completion bash|zsh`: shell completion of every command, verb, option and
choice, made from the command line's own parser (so it cannot drift from it). Options
that take a path complete file names. `--install` puts it where the shell finds it:

  bash  $XDG_DATA_HOME/bash-completion/completions/polypod (~/.local/share/...), which
        bash-completion loads the first time `polypod` is completed;
  zsh   ~/.zfunc/_polypod, the bash function through zsh's bashcompinit, and the two
        lines that load it added to ~/.zshrc once.
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path

ZSHRC_LINES = ("fpath=(~/.zfunc $fpath)", "autoload -U compinit && compinit")


def register(sub) -> None:
    p = sub.add_parser("completion", help="shell completion for bash or zsh (--install puts it in place)",
                       description="Print the completion script of polypod for bash or zsh, or with --install "
                                   "write it where the shell finds it: open a new shell afterwards.")
    p.add_argument("shell", choices=("bash", "zsh"), help="the shell")
    p.add_argument("--install", action="store_true", help="write it into your shell's completion folder")
    p.set_defaults(func=completion)


def _tree(parser, key: str, words: dict, values: dict, subs: dict) -> None:
    """Per command path (`polypod`, `polypod servo`, ...): the words offered, the options
    taking a value (their choices, or "" for a path) and the verbs below it."""
    here, verbs = [], []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, child in action.choices.items():
                verbs.append(name)
                _tree(child, f"{key} {name}", words, values, subs)
        elif action.option_strings:
            if action.help == argparse.SUPPRESS:
                continue
            here += action.option_strings
            if action.nargs != 0:
                for opt in action.option_strings:
                    values[f"{key} {opt}"] = " ".join(map(str, action.choices or ()))
        elif action.choices:                   # a positional with choices (completion's shell, say)
            here += [str(c) for c in action.choices]
    words[key] = " ".join(verbs + here)
    subs[key] = " ".join(verbs)


def script(parser) -> str:
    words, values, subs = {}, {}, {}
    _tree(parser, "polypod", words, values, subs)

    def table(name, d):
        rows = "".join(f'    ["{k}"]="{v}"\n' for k, v in sorted(d.items()))
        return f"typeset -gA {name}\n{name}=(\n{rows})\n"
    return ("# polypod completion (polypod completion bash|zsh); made from polypod's own parser\n"
            + table("_polypod_words", words) + table("_polypod_values", values) + table("_polypod_subs", subs)
            + '''_polypod() {
    local cur="${COMP_WORDS[COMP_CWORD]}" prev="${COMP_WORDS[COMP_CWORD-1]}" key="polypod" i w
    for ((i = 1; i < COMP_CWORD; i++)); do          # the command and verb typed so far
        w="${COMP_WORDS[i]}"
        if [[ " ${_polypod_subs[$key]} " == *" $w "* ]]; then key="$key $w"; fi
    done
    if [[ -n "${_polypod_values[$key $prev]+set}" ]]; then     # the value of an option
        if [[ -n "${_polypod_values[$key $prev]}" ]]; then
            COMPREPLY=($(compgen -W "${_polypod_values[$key $prev]}" -- "$cur"))
        else
            COMPREPLY=($(compgen -f -- "$cur"))
        fi
        return 0
    fi
    COMPREPLY=($(compgen -W "${_polypod_words[$key]}" -- "$cur"))
    if [[ -z "${_polypod_subs[$key]}" && "$cur" != -* ]]; then    # a file argument (a recording, a board)
        COMPREPLY+=($(compgen -f -- "$cur"))
    fi
    return 0
}
complete -o filenames -F _polypod polypod
''')


def completion(args) -> int:
    from polypod.boards.files import write_atomic
    from polypod.cli import build_parser
    text = script(build_parser())
    if args.shell == "zsh":
        text = "#compdef polypod\nautoload -U +X bashcompinit && bashcompinit\n" + text
    if not args.install:
        print(text, end="")
        return 0
    home = Path.home()
    if args.shell == "bash":
        folder = Path(os.environ.get("XDG_DATA_HOME") or home / ".local" / "share") / "bash-completion" / "completions"
        path = folder / "polypod"
    else:
        folder, path = home / ".zfunc", home / ".zfunc" / "_polypod"
    folder.mkdir(parents=True, exist_ok=True)
    write_atomic(path, text)
    print(f"wrote {path}")
    if args.shell == "zsh":
        rc = home / ".zshrc"
        have = rc.read_text(encoding="utf-8") if rc.exists() else ""
        missing = [line for line in ZSHRC_LINES if line not in have]
        if missing:
            write_atomic(rc, have + ("" if not have or have.endswith("\n") else "\n")
                         + "# polypod completion\n" + "".join(line + "\n" for line in missing))
            print(f"added to {rc}: " + "; ".join(missing))
    print("open a new shell: polypod <Tab> completes")
    return 0

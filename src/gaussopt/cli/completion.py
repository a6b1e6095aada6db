"""``gaussopt completion``: a shell completion script, generated from the command line's own
parser (so a new command or option completes without editing the script).

bash: ``eval "$(gaussopt completion bash)"`` (or save it under
``~/.local/share/bash-completion/completions/gaussopt``); zsh: ``eval "$(gaussopt completion
zsh)"`` (the same function through zsh's ``bashcompinit``). It completes the commands,
their options, the shipped problem names and ``*.yaml`` files where a problem is expected,
folders where a folder is expected, files after ``identify --log``, and the choices of options that have them.
"""

from __future__ import annotations

import argparse
import shlex

from .common import EXIT_OK

SHELLS = ("bash", "zsh")

FOLDER_ARGS = ("out", "warm_start", "run", "plan")
"""Destinations that name a folder (``--out``, ``--warm-start``, ``track --plan``, the folder
of ``report`` and ``animate``): completed with directories."""
FILE_ARGS = ("log",)
"""Destinations that name a file (``identify --log``): completed with files and directories."""
PROBLEM_ARGS = ("problem", "problems")
"""Destinations that name a problem: completed with the shipped names and ``*.yaml`` files."""


def add_parser(sub, root: argparse.ArgumentParser) -> None:
    """Add the ``completion`` subcommand to ``sub``; ``root`` is the top-level parser the
    script is generated from."""
    comp = sub.add_parser(
        "completion", help="print a shell completion script (bash, zsh)",
        description='Print a completion script for the shell. bash: eval "$(gaussopt completion '
                    'bash)"; zsh: eval "$(gaussopt completion zsh)". Put that line in ~/.bashrc or '
                    "~/.zshrc to keep it.")
    comp.add_argument("shell", nargs="?", choices=SHELLS, default="bash", help="the shell (default: bash)")
    comp.set_defaults(handler=lambda args: run(args, root))


def _commands(root: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    """The subcommands of ``root`` by name."""
    for action in root._actions:  # argparse keeps its subparsers here
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def _words(items) -> str:
    """``items`` as one shell-quoted, space-separated string."""
    return " ".join(shlex.quote(str(w)) for w in items)


def _value_completion(action: argparse.Action) -> str:
    """The bash words that complete one value of an option or positional."""
    if action.choices is not None:
        return f'COMPREPLY=( $(compgen -W "{_words(action.choices)}" -- "$cur") )'
    if action.dest in FOLDER_ARGS:
        return 'COMPREPLY=( $(compgen -d -- "$cur") )'
    if action.dest in FILE_ARGS:
        return 'COMPREPLY=( $(compgen -f -- "$cur") )'
    if action.dest in PROBLEM_ARGS:
        return ('COMPREPLY=( $(compgen -W "$_gaussopt_problems" -- "$cur") '
                '$(compgen -d -- "$cur") $(compgen -f -X \'!*.yaml\' -- "$cur") )')
    return "COMPREPLY=()"


def script(root: argparse.ArgumentParser, shell: str = "bash") -> str:
    """The completion script for ``shell`` (``bash`` or ``zsh``)."""
    from ..problem import shipped_problems

    cmds = _commands(root)
    top = [s for a in root._actions for s in a.option_strings]
    out = [f"# gaussopt completion ({shell}): eval \"$(gaussopt completion {shell})\""]
    if shell == "zsh":
        out.append("autoload -U +X bashcompinit && bashcompinit")
    out += [
        f'_gaussopt_problems="{_words(p.stem for p in shipped_problems())}"',
        "_gaussopt() {",
        '    local cur="${COMP_WORDS[COMP_CWORD]}" prev="${COMP_WORDS[COMP_CWORD-1]}" cmd="" i',
        "    for ((i = 1; i < COMP_CWORD; i++)); do",
        '        case "${COMP_WORDS[i]}" in -*) ;; *) cmd="${COMP_WORDS[i]}"; break ;; esac',
        "    done",
        '    if [[ -z "$cmd" ]]; then',
        f'        COMPREPLY=( $(compgen -W "{_words([*cmds, *top])}" -- "$cur") )',
        "        return 0",
        "    fi",
        '    case "$cmd" in',
    ]
    for name, sub in cmds.items():
        options = [a for a in sub._actions if a.option_strings]
        positionals = [a for a in sub._actions if not a.option_strings]
        out.append(f"    {name})")
        valued = [a for a in options if a.nargs != 0]
        if valued:
            out.append('        case "$prev" in')
            for a in valued:
                out.append(f"            {'|'.join(a.option_strings)}) {_value_completion(a)}; return 0 ;;")
            out.append("        esac")
        opts = [s for a in options for s in a.option_strings]
        out.append('        if [[ "$cur" == -* ]]; then')
        out.append(f'            COMPREPLY=( $(compgen -W "{_words(opts)}" -- "$cur") ); return 0')
        out.append("        fi")
        out.append(f"        {_value_completion(positionals[0]) if positionals else 'COMPREPLY=()'}")
        out.append("        ;;")
    out += [
        "    esac",
        "    return 0",
        "}",
        "complete -o filenames -F _gaussopt gaussopt",
        "",
    ]
    return "\n".join(out)


def run(args, root: argparse.ArgumentParser) -> int:
    """``gaussopt completion [SHELL]``: print the completion script of ``root`` for
    ``args.shell``. Returns the exit code 0."""
    print(script(root, args.shell), end="")
    return EXIT_OK

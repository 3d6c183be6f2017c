"""The docs' command blocks are well formed (nothing heavy is run here).

``tests/integration/doc_commands.py`` runs them all; these tests only parse them: every
shell command is valid bash, every ``hlle-uv`` option it uses exists, every
documented exit code is one the command has, the Python blocks compile,
and docs/cli.md lists every option of the four ``--help`` pages.  Set
``HLLE_UV_DOC_COMMANDS=1`` to also run every command (about a minute).
"""

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import doc_commands

REPO = doc_commands.REPO
BIN = Path(sys.executable).parent
EXIT_CODES = {0, 1, 2, 3, 4, 130}
SUBCOMMANDS = ("metrics", "compare", "plot")
COMMANDS = doc_commands.commands()


def _help(sub=None):
    exe = BIN / "hlle-uv"
    if not exe.exists():
        pytest.skip("hlle-uv is not installed next to this interpreter")
    argv = [str(exe)] + ([sub] if sub else []) + ["--help"]
    return subprocess.run(argv, capture_output=True, text=True, check=True).stdout


def _options(help_text):
    """Option names of a click --help page (its Options section)."""
    section = help_text.split("Options:", 1)[1]
    return set(re.findall(r"(?:^|[\s,])(--?[a-zA-Z][\w-]*)", section))


_OPTIONS = {}


def options(sub=None):
    if sub not in _OPTIONS:
        _OPTIONS[sub] = _options(_help(sub))
    return _OPTIONS[sub]


def _invocations(text):
    """(subcommand, words) for every hlle-uv call in a shell command."""
    lex = shlex.shlex(text.replace("\\\n", " "), posix=True, punctuation_chars=True)
    lex.whitespace_split = True
    lex.commenters = "#"
    words = list(lex)
    calls, i = [], 0
    while i < len(words):
        if Path(words[i]).name == "hlle-uv":
            j = i + 1
            while j < len(words) and not set(words[j]) <= set("|&;()<>"):
                j += 1
            args = words[i + 1:j]
            sub = args[0] if args and args[0] in SUBCOMMANDS else None
            calls.append((sub, args[1:] if sub else args))
            i = j
        else:
            i += 1
    return calls


def test_docs_have_commands():
    files = {c.file for c in COMMANDS}
    assert "README.md" in files and "docs/ci.md" in files
    assert len(COMMANDS) >= 20


def test_readme_opens_with_the_setup_commands():
    """The build tools, the editable install with a flattened sample, the tests."""
    readme = [c for c in COMMANDS if c.file == "README.md"]
    setup = [c for c in readme if c.role == "setup"]
    assert [c.text for c in readme[:len(setup)]] == [c.text for c in setup]
    assert len(setup) == 2
    assert "pip install meson-python meson ninja" in setup[0].text
    assert "pip install --no-build-isolation -e '.[test]'" in setup[0].text
    assert "hlle-uv sample_meshes/" in setup[0].text
    assert "pytest" in setup[1].text


@pytest.mark.parametrize("cmd", [c for c in COMMANDS if c.kind in ("sh", "script")],
                         ids=lambda c: c.where)
def test_shell_commands_parse(cmd):
    p = subprocess.run(["bash", "-n", "-c", cmd.text], capture_output=True, text=True, check=False)
    assert p.returncode == 0, p.stderr


@pytest.mark.parametrize("cmd", [c for c in COMMANDS if c.kind == "python"],
                         ids=lambda c: c.where)
def test_python_blocks_compile(cmd):
    compile(cmd.text, cmd.where, "exec")


@pytest.mark.parametrize("cmd", COMMANDS, ids=lambda c: c.where)
def test_expected_exit_codes_exist(cmd):
    assert cmd.expected in EXIT_CODES


@pytest.mark.parametrize("cmd", [c for c in COMMANDS if c.kind in ("sh", "script", "file")],
                         ids=lambda c: c.where)
def test_hlle_uv_options_exist(cmd):
    for sub, args in _invocations(cmd.text):
        known = options(sub)
        for word in args:
            if word == "--":
                break
            name = word.split("=", 1)[0]
            if re.fullmatch(r"--?[a-zA-Z][\w-]*", name):
                assert name in known, f"{cmd.where}: hlle-uv {sub or ''} has no option {name}"


def _files_written(args):
    """Files one main-command call writes (with an OBJ's .mtl and .png)."""
    out, it = [], iter(args)
    for word in it:
        if word in ("-o", "--output", "--uv-plot", "--preview", "--summary", "--metrics"):
            target = next(it, "-")
            if target == "-":
                continue
            out.append(target)
            if word in ("-o", "--output") and target.endswith(".obj"):
                out += [target[:-4] + ".mtl", target[:-4] + ".png"]
    return out


def _files_read(args):
    read, it = [], iter(args)
    for word in it:
        if word.startswith("-"):
            if word not in ("-v", "-vv", "-q", "--all") and "=" not in word:
                next(it, None)
            continue
        read.append(word)
    it = iter(args)
    for word in it:
        if word == "--texture":
            read.append(next(it, ""))
    return read


def test_examples_do_not_write_over_their_files():
    """No command writes one of its own inputs, or a file another command wrote.

    Commands documented to exit 2 are the exception: they show the refusal
    of such a collision, and write nothing.
    """
    written = {}
    for c in COMMANDS:
        if c.role != "run" or c.kind != "sh" or c.expected == 2:
            continue
        for sub, args in _invocations(c.text):
            if sub is not None:
                continue
            out = _files_written(args)
            clash = set(out) & set(_files_read(args))
            assert not clash, f"{c.where} writes over its input {sorted(clash)}"
            for target in out:
                assert target not in written, \
                    f"{c.where} writes {target}, which {written[target]} wrote"
                written[target] = c.where


@pytest.mark.parametrize("sub", [None, *SUBCOMMANDS])
def test_cli_md_lists_every_option(sub):
    text = (REPO / "docs" / "cli.md").read_text(encoding="utf-8")
    title = "## Options" if sub is None else f"## `hlle-uv {sub} "
    start = text.index(title)
    end = text.find("\n## ", start + 1)
    section = text[start:end if end > 0 else None]
    documented = set(re.findall(r"`[^`]*?(--?[a-zA-Z][\w-]*)", section))
    documented |= set(re.findall(r"(?<![\w-])(--?[a-zA-Z][\w-]*)", section))
    missing = sorted(options(sub) - documented)
    assert not missing, f"docs/cli.md, {title}: missing {missing}"


def test_exit_code_tables_agree():
    from hlle_uv import errors

    codes = {v for k, v in vars(errors).items() if k.startswith("EXIT_")}
    for doc in ("README.md", "docs/cli.md"):
        text = (REPO / doc).read_text(encoding="utf-8")
        table = text[text.index("## Exit codes"):]
        table = table[: table.find("\n## ", 1)]
        listed = {int(m) for m in re.findall(r"^\| (\d+) \|", table, flags=re.MULTILINE)}
        assert codes <= listed, f"{doc}: exit codes {sorted(codes - listed)} missing"
        assert listed == EXIT_CODES, f"{doc}: {sorted(listed)}"


@pytest.mark.skipif(os.environ.get("HLLE_UV_DOC_COMMANDS") != "1",
                    reason="set HLLE_UV_DOC_COMMANDS=1 to run every documented command")
def test_every_documented_command_runs():
    assert doc_commands.main([]) == 0

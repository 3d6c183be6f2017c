#!/usr/bin/env python3
"""Run the shell commands of README.md and docs/*.md as a reader would.

Every fenced block tagged ``sh``, ``bash``, ``shell`` or ``console`` is a
list of commands, and every ``python`` block is a script.  The checker takes
them in document order (README.md first, then ``docs/*.md`` sorted by name)
and runs them one after another in ONE fresh, empty temporary folder, with
the virtual environment's ``bin`` first on ``PATH`` and ``HLLE_UV_REPO`` set
to the repository root.  It prints, per command, the exit code the docs
expect and the one it got, and exits 1 if any differs.

Conventions in the Markdown (so that the docs stay readable):

* One command per line; a line ending in ``\\`` continues on the next.
  Blank lines and whole-line ``#`` comments are skipped.
* A block whose first line is a ``#!`` line is one script, run whole with
  bash (``exit $code`` and variables work across its lines).
* In a ``console`` block only lines starting with ``$ `` are commands; the
  other lines are output.
* A command is expected to exit 0 unless its trailing comment starts with
  ``exit N`` (``hlle-uv compare a.json b.json  # exit 3: stretch regressed``);
  for a script, a whole-line ``# exit N`` comment anywhere in it.
* ``<!-- doc-commands: skip -->`` on the line before a fence marks the block
  as illustrative only (never run, still parsed by the tests).
* ``<!-- doc-commands: file PATH -->`` before a block: the reader is told
  to save the block as PATH; the checker writes it there (relative to the
  work folder) and later commands run it (``bash PATH``).
* ``<!-- doc-commands: setup -->`` marks the README's quick start: it runs
  in the repository root of a fresh clone, not in the empty folder.  It is
  run only with ``--fresh-clone``; otherwise it is listed as skipped and the
  environment this script runs in is used.

Each command runs in its own ``bash -c`` (``set -o pipefail``): only files
carry state from one command to the next, as they would between a reader's
copy-pastes into separate terminals.

Usage::

    .venv/bin/python tests/integration/doc_commands.py            # run everything
    .venv/bin/python tests/integration/doc_commands.py --list     # show, run nothing
    .venv/bin/python tests/integration/doc_commands.py --fresh-clone   # also the quick start
    .venv/bin/python tests/integration/doc_commands.py --keep -v  # keep the folder, show output

The module is also imported by ``tests/test_doc_commands.py``, which checks
that the blocks are well formed without running them.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SHELL_LANGS = {"sh", "bash", "shell", "console"}
PYTHON_LANGS = {"python", "py"}
FENCE = re.compile(r"^(\s*)(`{3,}|~{3,})\s*([\w+-]*)")
MARKER = re.compile(r"<!--\s*doc-commands:\s*([\w-]+)(?:\s+(\S+))?\s*-->")
EXPECT = re.compile(r"(?:^|\s)#\s*exit\s+(\d+)\b")
EXPECT_LINE = re.compile(r"^\s*#\s*exit\s+(\d+)\b")


@dataclasses.dataclass
class Command:
    file: str          # path relative to the repository
    line: int          # 1-based line of the command's first line
    kind: str          # "sh", "script", "python" or "file"
    text: str          # what is run
    expected: int = 0
    role: str = "run"  # "run", "setup" or "skip"
    path: str = ""     # kind "file": where the block is saved

    @property
    def where(self):
        return f"{self.file}:{self.line}"

    def short(self, width=80):
        first = self.text.strip().splitlines()[0] if self.text.strip() else ""
        if self.kind == "file":
            return f"[saved as {self.path}, {len(self.text.strip().splitlines())} lines]"
        if self.kind != "sh" or "\n" in self.text.strip():
            first = f"[{self.kind}, {len(self.text.strip().splitlines())} lines] {first}"
        return first if len(first) <= width else first[: width - 3] + "..."


def doc_files(repo=REPO):
    """README.md, then docs/*.md by name: the order the checker runs them in."""
    files = [repo / "README.md"]
    files += sorted((repo / "docs").glob("*.md"))
    return [f for f in files if f.is_file()]


def blocks(path, repo=REPO):
    """Yield (lang, first_line, lines, marker) for each fenced block of *path*."""
    lines = Path(path).read_text(encoding="utf-8").splitlines()
    i = 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        indent, fence, lang = m.group(1), m.group(2), m.group(3).lower()
        marker = None
        j = i - 1
        while j >= 0 and not lines[j].strip():
            j -= 1
        if j >= 0:
            mm = MARKER.search(lines[j])
            marker = (mm.group(1), mm.group(2)) if mm else None
        body = []
        k = i + 1
        while k < len(lines) and not lines[k].strip().startswith(fence[0] * len(fence)):
            text = lines[k]
            if indent and text.startswith(indent):
                text = text[len(indent):]
            body.append(text)
            k += 1
        yield lang, i + 2, body, marker
        i = k + 1


def _split_commands(body, first_line, console):
    """Commands of a sh/console block: (line, text) with continuations joined."""
    out = []
    current, start = [], None
    for n, raw in enumerate(body):
        line = raw.rstrip()
        if not current:
            if console:
                if not line.startswith("$ "):
                    continue
                line = line[2:]
            if not line.strip() or line.lstrip().startswith("#"):
                continue
            start = first_line + n
        elif console and line.startswith("> "):
            line = line[2:]
        current.append(line)
        if not line.endswith("\\"):
            out.append((start, "\n".join(current)))
            current = []
    if current:
        out.append((start, "\n".join(current)))
    return out


def commands(files=None, repo=REPO):
    """Every command of the docs, in the order the checker runs them."""
    result = []
    for path in files or doc_files(repo):
        rel = str(Path(path).resolve().relative_to(repo))
        for lang, first, body, marker in blocks(path, repo):
            name, arg = marker or (None, None)
            role = {"skip": "skip", "setup": "setup"}.get(name, "run")
            if name == "file":
                result.append(Command(rel, first, "file", "\n".join(body) + "\n", 0, role, arg))
                continue
            if lang in PYTHON_LANGS:
                text = "\n".join(body) + "\n"
                exp = next((int(m.group(1)) for l in body if (m := EXPECT_LINE.match(l))), 0)
                result.append(Command(rel, first, "python", text, exp, role))
            elif lang in SHELL_LANGS:
                if body and body[0].startswith("#!"):
                    text = "\n".join(body) + "\n"
                    exp = next((int(m.group(1)) for l in body if (m := EXPECT_LINE.match(l))), 0)
                    result.append(Command(rel, first, "script", text, exp, role))
                    continue
                for line, text in _split_commands(body, first, lang == "console"):
                    last = text.splitlines()[-1]
                    m = EXPECT.search(last)
                    result.append(Command(rel, line, "sh", text, int(m.group(1)) if m else 0, role))
    return result


def environment(bin_dir, repo):
    env = dict(os.environ)
    env["PATH"] = f"{bin_dir}{os.pathsep}{env.get('PATH', '')}"
    env["VIRTUAL_ENV"] = str(Path(bin_dir).parent)
    env["HLLE_UV_REPO"] = str(repo)
    env.pop("PYTHONHOME", None)
    return env


def run_one(cmd, cwd, env, timeout):
    if cmd.kind == "file":
        target = Path(cwd) / cmd.path
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(cmd.text, encoding="utf-8")
        return 0, "", "", 0.0
    if cmd.kind == "python":
        argv = [str(Path(env["VIRTUAL_ENV"]) / "bin" / "python"), "-c", cmd.text]
    elif cmd.kind == "script":
        argv = ["bash", "-c", cmd.text]
    else:
        argv = ["bash", "-o", "pipefail", "-c", cmd.text]
    t0 = time.monotonic()
    try:
        p = subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True,
                           timeout=timeout, stdin=subprocess.DEVNULL, check=False)
        code, out, err = p.returncode, p.stdout, p.stderr
    except subprocess.TimeoutExpired as e:
        code = "timeout"
        out = e.stdout.decode(errors="replace") if isinstance(e.stdout, bytes) else (e.stdout or "")
        err = e.stderr.decode(errors="replace") if isinstance(e.stderr, bytes) else (e.stderr or "")
    return code, out, err, time.monotonic() - t0


def _tail(text, n=8):
    lines = text.rstrip().splitlines()
    return "\n".join("      | " + l for l in lines[-n:])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("files", nargs="*", type=Path,
                    help="Markdown files (default: README.md, then docs/*.md by name)")
    ap.add_argument("--repo", type=Path, default=REPO, help="repository root (default: this one)")
    ap.add_argument("--bin", type=Path, default=None,
                    help="bin folder put first on PATH (default: this interpreter's)")
    ap.add_argument("--fresh-clone", action="store_true",
                    help="git clone the repository, run the setup block there, use its .venv")
    ap.add_argument("--list", action="store_true", help="list the commands, run nothing")
    ap.add_argument("--keep", action="store_true", help="keep the work folder")
    ap.add_argument("--timeout", type=float, default=600, help="seconds per command")
    ap.add_argument("-v", "--verbose", action="store_true", help="show every command's output")
    args = ap.parse_args(argv)

    repo = args.repo.resolve()
    cmds = commands([f.resolve() for f in args.files] or None, repo)
    if args.list:
        for c in cmds:
            print(f"{c.where:24} {c.role:5} exit {c.expected:<3} {c.short(100)}")
        return 0

    base = Path(tempfile.mkdtemp(prefix="hlle-uv-docs-"))
    work = base / "work"
    work.mkdir()
    bin_dir = args.bin.resolve() if args.bin else Path(sys.executable).parent
    clone = None
    if args.fresh_clone:
        clone = base / "clone"
        subprocess.run(["git", "clone", "-q", str(repo), str(clone)], check=True)
        bin_dir = clone / ".venv" / "bin"
    env = environment(bin_dir, clone or repo)
    print(f"work folder: {work}\nPATH first: {bin_dir}\nHLLE_UV_REPO={env['HLLE_UV_REPO']}\n")

    failures = 0
    print(f"{'where':24} {'expect':>6} {'got':>7} {'s':>6}  command")
    for c in cmds:
        if c.role == "skip" or (c.role == "setup" and clone is None):
            print(f"{c.where:24} {c.expected:>6} {'-':>7} {'':>6}  {c.short()}  [{c.role}: not run]")
            continue
        cwd = clone if c.role == "setup" else work
        setup_env = env if c.role != "setup" else {**env, "PATH": os.environ.get("PATH", "")}
        code, out, err, secs = run_one(c, cwd, setup_env, args.timeout)
        ok = code == c.expected
        failures += not ok
        flag = "" if ok else "   <-- MISMATCH"
        print(f"{c.where:24} {c.expected:>6} {code!s:>7} {secs:6.1f}  {c.short()}{flag}")
        if args.verbose or not ok:
            if out.strip():
                print("    stdout:\n" + _tail(out, 1000 if args.verbose else 8))
            if err.strip():
                print("    stderr:\n" + _tail(err, 1000 if args.verbose else 8))
    n_run = sum(1 for c in cmds if c.role == "run" or (c.role == "setup" and clone))
    print(f"\n{n_run} run, {failures} mismatched, "
          f"{len(cmds) - n_run} not run (illustrative or setup)")
    if args.keep:
        print(f"kept {base}")
    else:
        shutil.rmtree(base, ignore_errors=True)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())

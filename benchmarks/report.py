"""Shared by the benchmark scripts: their sections of docs/benchmarks.md."""

from __future__ import annotations

from pathlib import Path

DOC = Path(__file__).resolve().parent.parent / "docs" / "benchmarks.md"


def write_section(section):
    """Replace the section whose ``## `` heading starts ``section``, or append it."""
    marker = section.split("\n", 1)[0]
    text = DOC.read_text() if DOC.exists() else "# Benchmarks\n\n"
    if marker in text:
        head, _, rest = text.partition(marker)
        nxt = rest.find("\n## ")
        text = head + section + (rest[nxt + 1:] if nxt >= 0 else "")
    else:
        text = text.rstrip("\n") + "\n\n" + section
    DOC.write_text(text)

def git_commit():
    """The short hash of the checkout the benchmark runs (``unknown`` outside git)."""
    import subprocess
    from pathlib import Path

    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, cwd=Path(__file__).parent,
                              check=False).stdout.strip() or "unknown"
    except OSError:
        return "unknown"

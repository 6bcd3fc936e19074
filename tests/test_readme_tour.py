"""The README's Tour runs as written: every ```bash block, in order, against a live server.

What is checked (docs/CONTRIBUTING.md, "Writing a README tour block", has the rules for authors):

* every ```bash block between ``## Tour`` and the next ``## `` heading runs, in README order,
  in ONE bash process with ``set -euo pipefail`` (variables carry over from block to block),
  against ``hilstab serve`` on a free 127.0.0.1 port on a fresh SQLite database with the
  reference models seeded; ``HILSTAB_URL`` names that server, ``TMPDIR`` a folder of the test;
* a failing command fails the test, naming the README line and printing its output;
* every expected-output comment ``# => TEXT`` must match a line of its step's output, in
  order: literal text, ``...`` for anything within the line, any run of whitespace for a run
  of whitespace; a step is the code since the previous ``# =>``;
* the tour writes nothing into the checkout: bash starts in a stand-in checkout (a folder of
  symbolic links to the checkout's top-level entries), where any new file shows, and no file
  named in the tour appears in ``git status`` of the real checkout during the run.

The tour needs ``bash``, ``curl`` and ``jq``; without them the live test skips, except with
``CI=true``, where it fails.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from tests.live import free_port, running_server

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")
TOUR_TIMEOUT_S = 600.0  # a hang detector: 56 steps took 313 s at load 15 on 2 cores (CLI start-up dominates)
MARKER = "@@hilstab-tour-step-{}@@"
MARKER_RE = re.compile(r"\n?@@hilstab-tour-step-\d+@@ ([0-9.]+)\n")
EXPECT_OWN_LINE = re.compile(r"^\s*# =>\s?(.*)$")
EXPECT_TRAILING = re.compile(r"\s# =>\s?(.*)$")
HEREDOC = re.compile(r"<<(-?)\s*(['\"]?)([A-Za-z_][A-Za-z0-9_]*)\2")


class TourFormatError(ValueError):
    """The README's Tour breaks a rule of its format (a ``# =>`` with no command, ...)."""


@dataclass
class Step:
    """Code up to (and including) the command that an expected-output group follows."""

    code: list[str]
    expected: list[str]
    line: int  # README line of the step's first line
    section: str


@dataclass
class Block:
    section: str
    line: int  # README line of the block's first code line
    code: list[str] = field(default_factory=list)


def tour_blocks(readme_text: str) -> list[Block]:
    """The ```bash blocks between ``## Tour`` and the next level-2 heading."""
    lines = readme_text.splitlines()
    try:
        start = next(i for i, s in enumerate(lines) if s.strip() == "## Tour")
    except StopIteration:
        raise TourFormatError("README.md has no '## Tour' heading") from None
    blocks: list[Block] = []
    section = "Tour"
    current: Block | None = None
    fence = ""
    for i in range(start + 1, len(lines)):
        s = lines[i]
        if current is None and not fence:
            if s.startswith("## "):
                break
            if s.startswith("### "):
                section = s[4:].strip()
            elif s.startswith("```"):
                if s.strip() == "```bash":
                    current = Block(section, i + 2)
                else:
                    fence = s.strip()
        elif fence:
            if s.strip() == "```":
                fence = ""
        else:
            assert current is not None
            if s.strip() == "```":
                blocks.append(current)
                current = None
            else:
                current.code.append(s)
    if current is not None or fence:
        raise TourFormatError(f"an unclosed code fence in the Tour (section {section!r})")
    return blocks


def steps_of(block: Block) -> list[Step]:
    """Split a block at its ``# =>`` comments (heredoc bodies are left alone)."""
    steps: list[Step] = []
    code: list[str] = []
    expected: list[str] = []
    first = block.line
    closing = False
    heredoc: tuple[str, bool] | None = None

    def flush(next_line: int) -> None:
        nonlocal code, expected, first, closing
        if code or expected:
            steps.append(Step(code, expected, first, block.section))
        code, expected, first, closing = [], [], next_line, False

    for k, s in enumerate(block.code):
        n = block.line + k
        if heredoc is not None:
            code.append(s)
            word, dash = heredoc
            if (s.lstrip("\t") if dash else s) == word:
                heredoc = None
            continue
        own = EXPECT_OWN_LINE.match(s)
        if own:
            if not any(c.strip() and not c.lstrip().startswith("#") for c in code):
                raise TourFormatError(f"README.md:{n}: '# =>' with no command before it in its step")
            if code and code[-1].rstrip().endswith("\\"):
                raise TourFormatError(f"README.md:{n}: '# =>' after a continued line")
            expected.append(own.group(1).rstrip())
            closing = True
            continue
        if closing:
            flush(n)
        code.append(s)
        trailing = EXPECT_TRAILING.search(s)
        if trailing:
            expected.append(trailing.group(1).rstrip())
            closing = True
        m = HEREDOC.search(s.split(" # ")[0])
        if m:
            heredoc = (m.group(3), m.group(1) == "-")
    if heredoc is not None:
        raise TourFormatError(f"README.md:{block.line}: a heredoc is not closed in its block")
    flush(block.line + len(block.code))
    return steps


def _ws(s: str) -> str:
    return " ".join(s.split())


def line_matches(expected: str, line: str) -> bool:
    """Literal text with ``...`` for anything; whitespace runs compare equal."""
    pieces = [_ws(p) for p in expected.split("...")]
    pos = 0
    text = _ws(line)
    for p in pieces:
        if not p:
            continue
        at = text.find(p, pos)
        if at < 0:
            return False
        pos = at + len(p)
    return True


def unmatched(expected: list[str], output: str) -> str | None:
    """The first expected line with no matching output line after the previous match."""
    lines = output.splitlines()
    pos = 0
    for e in expected:
        hit = next((j for j in range(pos, len(lines)) if line_matches(e, lines[j])), None)
        if hit is None:
            return e
        pos = hit + 1
    return None


def script_of(steps: list[Step]) -> str:
    """One bash script: the steps, each followed by a marker line on stdout."""
    out = ["set -euo pipefail"]
    for k, st in enumerate(steps):
        out += st.code
        out.append(f"printf '\\n%s %s\\n' '{MARKER.format(k)}' \"$(date +%s.%N)\"")
    return "\n".join(out) + "\n"


@dataclass
class TourRun:
    returncode: int
    outputs: list[str]  # per step; the last one is partial when the run stopped early
    seconds: float
    step_seconds: list[float]  # of the steps that finished
    timed_out: bool = False


def run_tour(steps: list[Step], cwd: Path, env: dict[str, str], timeout_s: float = TOUR_TIMEOUT_S) -> TourRun:
    script = cwd.parent / "tour.sh"
    script.write_text(script_of(steps))
    t0, t0_wall = time.monotonic(), time.time()
    # a session of its own, so that on a timeout the whole group (bash and the hilstab or
    # curl it is waiting for) is killed, and what it printed so far is still reported
    proc = subprocess.Popen(
        ["bash", str(script)], cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL, start_new_session=True,
    )
    timed_out = False
    try:
        raw, _ = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        timed_out = True
        os.killpg(proc.pid, signal.SIGKILL)
        raw, _ = proc.communicate()
    seconds = time.monotonic() - t0
    text = raw.decode("utf-8", errors="replace")
    parts = MARKER_RE.split(text)  # [out0, time0, out1, time1, ..., rest]
    ends = [float(x) for x in parts[1::2]]
    step_seconds = [b - a for a, b in zip([t0_wall, *ends], ends, strict=False)]
    return TourRun(proc.returncode, parts[0::2], seconds, step_seconds, timed_out)


def failures(steps: list[Step], run: TourRun) -> list[str]:
    """What contradicts the README: a failing step, or an expected line not printed."""
    problems: list[str] = []
    done = len(run.outputs) - 1  # steps whose marker was printed
    for k in range(min(done, len(steps))):
        miss = unmatched(steps[k].expected, run.outputs[k])
        if miss is not None:
            problems.append(_describe(steps[k], run.outputs[k], f"expected a line matching\n    {miss}"))
    if run.returncode != 0:
        k = min(done, len(steps) - 1)
        what = (f"the tour did not finish in {run.seconds:.0f} s; it was running this step" if run.timed_out
                else f"the step failed (bash exit {run.returncode})")
        problems.append(_describe(steps[k], run.outputs[done], what))
    elif done != len(steps):
        problems.append(f"the tour stopped after {done} of {len(steps)} steps without an error")
    return problems


def _describe(step: Step, output: str, what: str) -> str:
    code = "\n".join("    " + c for c in step.code)
    tail = output[-3000:]
    return f"README.md:{step.line} ({step.section}): {what}\n  code:\n{code}\n  output:\n{tail}"


# ---------------------------------------------------------------- the format itself (no server)

def test_the_tour_has_blocks_and_expectations() -> None:
    blocks = tour_blocks(README.read_text())
    steps = [s for b in blocks for s in steps_of(b)]
    assert len(blocks) >= 8
    assert sum(len(s.expected) for s in steps) >= 30, "the Tour states what its commands print"
    setup = "\n".join(blocks[0].code)
    for needed in ("HILSTAB_URL", "mktemp -d", "cd "):
        assert needed in setup, f"the Tour's first block sets up {needed!r}"


def test_the_tour_blocks_follow_the_conventions() -> None:
    """No literal server address, /tmp path, .venv path, PYTHONPATH or hand-edited id placeholder."""
    blocks = tour_blocks(README.read_text())
    for b in blocks[1:]:
        for k, s in enumerate(b.code):
            where = f"README.md:{b.line + k}: {s.strip()}"
            assert "127.0.0.1" not in s and "localhost" not in s, f"use $HILSTAB_URL: {where}"
            assert "/tmp/" not in s, f"use a relative path (the tour runs in a temp folder): {where}"
            assert ".venv/" not in s and "PYTHONPATH" not in s, f"hilstab and python are on PATH: {where}"
            assert not re.search(r"/(models|rigs|measurements|analyses)/[A-Z][A-Z_]*\b", s), \
                f"an id placeholder needs a hand edit; capture the id in a variable: {where}"


def test_steps_split_at_expectations_and_skip_heredocs() -> None:
    block = Block("demo", 10, [
        "cat > a.json <<'JSON'",
        "# => not an expectation inside a heredoc",
        "JSON",
        "echo one   # => one",
        "# => also",
        "echo two",
        "echo three",
        "# => three",
        "echo four",
    ])
    steps = steps_of(block)
    assert [s.expected for s in steps] == [["one", "also"], ["three"], []]
    assert steps[0].code[:3] == ["cat > a.json <<'JSON'", "# => not an expectation inside a heredoc", "JSON"]
    assert steps[1].code == ["echo two", "echo three"] and steps[1].line == 15
    with pytest.raises(TourFormatError, match="no command"):
        steps_of(Block("demo", 1, ["# prose", "# => orphan"]))


def test_matching_is_literal_with_ellipsis_and_ordered() -> None:
    assert line_matches("b_max 185.36...N/mm", "b_max   185.3653 N/mm")
    assert line_matches('{"a":1...,"c":3}', '{"a":1,"b":2,"c":3}')
    assert not line_matches("185.4", "185.3653")
    assert not line_matches("a.c", "abc"), "literal, not a regex"
    assert unmatched(["one", "three"], "one\ntwo\nthree\n") is None
    assert unmatched(["three", "one"], "one\ntwo\nthree\n") == "one", "in order"


def test_the_runner_reports_a_wrong_expectation_and_a_failing_command(tmp_path: Path) -> None:
    """The checker can fail: a contradicted '# =>' and a failing command are both reported."""
    if shutil.which("bash") is None:
        pytest.skip("bash is not installed")
    (tmp_path / "cwd").mkdir()
    env = {"PATH": os.environ["PATH"]}
    steps = steps_of(Block("demo", 1, ["X=41", "echo $((X + 1))   # => 42", "echo hello  # => goodbye", "echo after"]))
    run = run_tour(steps, tmp_path / "cwd", env, timeout_s=30)
    problems = failures(steps, run)
    assert run.returncode == 0 and len(problems) == 1 and "goodbye" in problems[0] and "README.md:3" in problems[0]
    steps = steps_of(Block("demo", 1, ["echo start   # => start", "false | cat", "echo unreachable  # => unreachable"]))
    run = run_tour(steps, tmp_path / "cwd", env, timeout_s=30)
    problems = failures(steps, run)
    assert run.returncode != 0 and len(problems) == 1 and "failed" in problems[0] and "false | cat" in problems[0]
    steps = steps_of(Block("demo", 1, ["echo start   # => start", "sleep 30; echo late"]))
    run = run_tour(steps, tmp_path / "cwd", env, timeout_s=1)
    problems = failures(steps, run)
    assert run.timed_out and run.seconds < 10 and len(problems) == 1
    assert "did not finish" in problems[0] and "sleep 30" in problems[0]


# ---------------------------------------------------------------- the live tour

@pytest.fixture
def live_server(tmp_path: Path) -> Iterator[str]:
    """``hilstab serve`` on a fresh SQLite database (reference models seeded)."""
    hilstab = Path(sys.executable).parent / "hilstab"
    if not hilstab.exists():
        pytest.skip(f"no hilstab console script beside {sys.executable}")
    env = {k: v for k, v in os.environ.items() if not k.startswith("HILSTAB_")}
    env.update(HILSTAB_DATA_DIR=str(tmp_path / "data"), HILSTAB_SEED_ON_START="true")
    port = free_port()
    argv = [str(hilstab), "serve", "--upgrade", "--host", "127.0.0.1", "--port", str(port)]
    try:
        with running_server(argv, port, env, tmp_path / "server.log") as url:
            yield url
    except RuntimeError as exc:  # the README's own server command failed to start
        pytest.fail(str(exc))


def _stand_in_checkout(path: Path) -> set[str]:
    """A folder of symbolic links to the checkout's top-level entries; returns their names."""
    path.mkdir()
    names = set()
    for entry in ROOT.iterdir():
        if entry.name == ".git":
            continue
        (path / entry.name).symlink_to(entry, target_is_directory=entry.is_dir())
        names.add(entry.name)
    return names


def _git_status() -> set[str] | None:
    try:
        out = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=all"], cwd=ROOT,
            capture_output=True, text=True, timeout=60, check=True,
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    return {line[3:] for line in out.splitlines()}


def tour_text(readme_text: str) -> str:
    """The README from ``## Tour`` up to the next level-2 heading."""
    start = readme_text.index("## Tour")
    end = readme_text.find("\n## ", start + 1)
    return readme_text[start:] if end < 0 else readme_text[start:end]


def run_checked(steps: list[Step], tmp_path: Path, env: dict[str, str], named: set[str]) -> tuple[TourRun, list[str]]:
    """Run the steps from a stand-in checkout; the run and every problem found.

    ``named``: file names the tour's text mentions; one of them appearing in the real
    checkout's ``git status`` during the run is a write by the tour (other new files there
    are somebody else's work and are not the tour's to answer for).
    """
    checkout = tmp_path / "checkout"
    links = _stand_in_checkout(checkout)
    (tmp_path / "tmp").mkdir(exist_ok=True)
    env = {**env, "TMPDIR": str(tmp_path / "tmp")}
    before = _git_status()
    run = run_tour(steps, checkout, env)
    after = _git_status()
    problems = failures(steps, run)
    written = sorted(p.name for p in checkout.iterdir() if p.name not in links)
    if written:
        problems.append(f"the tour wrote into the checkout: {written}")
    if before is not None and after is not None:
        new = sorted(p for p in after - before if Path(p.rstrip("/")).name in named)
        if new:
            problems.append(f"the tour wrote into the checkout: {new}")
    return run, problems


def test_a_write_into_the_checkout_is_found(tmp_path: Path) -> None:
    if shutil.which("bash") is None:
        pytest.skip("bash is not installed")
    steps = steps_of(Block("demo", 1, ["echo {} > built.json", 'cd "$(mktemp -d)"', "echo {} > fine.json"]))
    run, problems = run_checked(steps, tmp_path, {"PATH": os.environ["PATH"]}, set())
    assert run.returncode == 0
    assert problems == ["the tour wrote into the checkout: ['built.json']"]


@pytest.mark.timeout(TOUR_TIMEOUT_S + 120)
def test_the_readme_tour_runs_as_written(live_server: str, tmp_path: Path) -> None:
    missing = [tool for tool in ("bash", "curl", "jq") if shutil.which(tool) is None]
    if missing:
        msg = f"the README tour needs {', '.join(missing)} (Debian: apt-get install curl jq)"
        if IN_CI:
            pytest.fail(msg)
        pytest.skip(msg)
    text = README.read_text()
    steps = [s for b in tour_blocks(text) for s in steps_of(b)]
    env = {k: v for k, v in os.environ.items() if not k.startswith("HILSTAB_")}
    env.update(
        HILSTAB_URL=live_server,
        PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
    )
    named = set(re.findall(r"[\w.-]+", tour_text(text)))
    run, problems = run_checked(steps, tmp_path, env, named)
    slowest = sorted(zip(run.step_seconds, steps, strict=False), key=lambda x: -x[0])[:5]
    timing = ", ".join(f"README.md:{st.line} {s:.1f} s" for s, st in slowest)
    print(f"README tour: {len(steps)} steps in {run.seconds:.1f} s; slowest: {timing}")
    assert not problems, f"the README tour ({len(steps)} steps, {run.seconds:.0f} s):\n\n" + "\n\n".join(problems)

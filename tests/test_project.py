"""The project's own contract: the README's commands exist and CI runs exactly the test command."""

from __future__ import annotations

import os
import re
import shlex
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def readme_commands() -> list[str]:
    text = (REPO / "README.md").read_text()
    setup = text.split("## Set up on a fresh machine")[1].split("## Tour")[0]
    return [b.strip() for b in re.findall(r"```bash\n(.*?)```", setup, re.S)]


def test_readme_has_the_two_setup_commands_and_they_exist() -> None:
    assert readme_commands() == ["bash scripts/serve.sh", "bash scripts/test.sh"]
    for cmd in readme_commands():
        script = REPO / shlex.split(cmd)[1]
        assert script.exists(), script
        body = script.read_text()
        assert "set -euo pipefail" in body


def test_ci_runs_exactly_the_readme_test_command() -> None:
    lines = [ln.strip() for ln in (REPO / ".ci" / "run").read_text().splitlines()
             if ln.strip() and not ln.strip().startswith("#")]
    assert "set -euo pipefail" in lines
    assert lines[-1] == readme_commands()[1]


def test_the_test_command_runs_every_check_and_fails_on_no_tests() -> None:
    body = (REPO / "scripts" / "test.sh").read_text()
    for needle in ("check_lock", "install_locked dev", "ruff\" check", "mypy\" app/engine",
                   "lint-imports", "-m pytest", '"$status" -eq 5'):
        assert needle in body, needle


def test_dockerfile_copies_what_exists() -> None:
    for line in (REPO / "Dockerfile").read_text().splitlines():
        if line.startswith("COPY "):
            for src in line.split()[1:-1]:
                assert (REPO / src).exists(), src


def test_a_hung_test_fails_on_the_per_test_timeout(tmp_path: Path) -> None:
    import subprocess
    import sys
    import tomllib

    options = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["pytest"]["ini_options"]
    assert 60 <= int(options["timeout"]) <= 900  # a hang fails long before CI's 90 minutes
    (tmp_path / "test_hang.py").write_text("import time\n\ndef test_hangs():\n    time.sleep(60)\n")
    # the same plugin with a 1 s limit: the sleeping test fails instead of running on
    # (only that plugin loaded: the others' start-up is what takes time here)
    env = dict(os.environ, PYTEST_DISABLE_PLUGIN_AUTOLOAD="1")
    run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "pytest_timeout",
                          "-o", "timeout=1", str(tmp_path / "test_hang.py")], capture_output=True, text=True,
                         timeout=50, cwd=tmp_path, env=env)
    assert run.returncode == 1 and "Timeout" in run.stdout, run.stdout[-2000:]


def _ensure_chromium(tmp_path: Path, chromium: Path, uid: int, ci: str = "") -> tuple[int, str, list[str]]:
    """Run test.sh's ensure_chromium with stand-ins for apt-get and id; (status, stderr, apt calls)."""
    import subprocess

    body = (REPO / "scripts" / "test.sh").read_text()
    function = re.search(r"^ensure_chromium\(\) \{\n.*?^\}\n", body, re.S | re.M)
    assert function, "test.sh defines ensure_chromium"
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir(exist_ok=True)
    log = tmp_path / "apt.log"
    for name, script in (("apt-get", f'#!/bin/sh\necho "$@" >> {log}\n'), ("id", f"#!/bin/sh\necho {uid}\n")):
        (bin_dir / name).write_text(script)
        (bin_dir / name).chmod(0o755)
    env = dict(os.environ, PATH=f"{bin_dir}:{os.environ['PATH']}", HILSTAB_CHROMIUM=str(chromium), CI=ci)
    run = subprocess.run(["bash", "-c", function.group(0) + "ensure_chromium"], env=env, capture_output=True,
                         text=True, timeout=30)
    calls = log.read_text().splitlines() if log.exists() else []
    log.unlink(missing_ok=True)
    return run.returncode, run.stderr, calls


def test_the_test_command_installs_chromium_when_it_is_missing(tmp_path: Path) -> None:
    body = (REPO / "scripts" / "test.sh").read_text()
    assert body.index("\nensure_chromium\n") < body.index("-m pytest")
    missing = tmp_path / "no-chromium"
    status, _, calls = _ensure_chromium(tmp_path, missing, uid=0)
    assert status == 0 and calls == ["update -qq", "install -y -qq chromium"]
    present = tmp_path / "chromium"
    present.write_text("#!/bin/sh\n")
    present.chmod(0o755)
    assert _ensure_chromium(tmp_path, present, uid=0)[2] == []           # there already: nothing
    status, err, calls = _ensure_chromium(tmp_path, missing, uid=1000)  # not root: say how
    assert status == 0 and calls == [] and "apt-get install -y chromium" in err
    assert _ensure_chromium(tmp_path, missing, uid=1000, ci="true")[0] == 1
